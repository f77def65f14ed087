"""What every command shares: the two consoles, one-line errors, option parsing and checks,
the SLURM options, and the table printer."""

from __future__ import annotations

import functools
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from soar_core.data.paths import default_expert_root
from soar_core.errors import SoarError, UsageError
from soar_core.runs.costs import SAC_STEPS_PER_S

# Only what --help needs is imported here (torch, gymnasium and numpy take a second to import):
# each command imports the rest of soar_core when it runs.
DEFAULT_ROOT = default_expert_root()
PAPER_MAIN_ENVS = ("Hopper-v5", "Walker2d-v5", "Ant-v5", "Humanoid-v5")  # its main figure
PAPER_EXPERT_ENVS = (*PAPER_MAIN_ENVS, "HalfCheetah-v5")  # every env it trained an expert for
# SAC training steps a second of an expert training on one core of this 2-core machine, for the
# rough time `collect-experts` announces (one table with the dry run's costs)
EXPERT_STEPS_PER_S = SAC_STEPS_PER_S

err = Console(stderr=True)
out = Console()


def one_line_errors(fn):
    """Expected errors become one line on stderr and exit 1 (domain) or 2 (usage)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SoarError as e:
            err.print(f"[red]error:[/red] {e}", highlight=False, soft_wrap=True)
            raise typer.Exit(e.exit_code) from None
        except BrokenPipeError:  # `soar status --json | head`: the reader has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise typer.Exit(0) from None
        except OSError as e:  # read-only folder, full disk, a file where a folder should be...
            where = f"{e.filename}: " if e.filename else ""
            err.print(f"[red]error:[/red] {where}{e.strerror or e}; nothing written before "
                      f"this point was removed", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper


# ------------------------------------------------------------------------------ parsing
def parse_list(text: str | None, kind: type, name: str) -> list | None:
    if text is None:
        return None
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--{name}: cannot read '{text}' as a list of {kind.__name__}") from None
    if not values:
        raise UsageError(f"--{name} is empty")
    if kind is float and not all(math.isfinite(v) for v in values):
        raise UsageError(f"--{name} must be finite, got {text}")
    return values


# Upper bounds of numeric options: beyond them a value is a typo, not a plan (and some would
# exhaust memory before failing).
LIMITS = {"trials": 100_000, "seeds": 2**31 - 1, "seed count": 100_000, "steps": 10**9, "experts": 100_000,
          "critics": 64, "tabular critics": 1000, "workers": 1024, "threads": 1024,
          "parallel": 100_000, "time-min": 366 * 24 * 60, "cpus": 1024, "gpus": 64,
          "mem-gb": 100_000, "n-boot": 100_000, "episodes": 100_000, "iterations": 100_000,
          "n-actions": 10_000, "seeds-per-job": 1024}


def folder_option(path: Path, name: str) -> None:
    """A folder option that names an existing file, or a path whose bytes are not UTF-8 (pyarrow
    could not read the curves back: the runs would train and then never count as done), is
    refused before anything is written."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        shown = str(os.fsencode(path))[2:-1]
        raise UsageError(f"--{name} {shown}: the path is not UTF-8 (its curves could not be read "
                         f"back); choose a UTF-8 name") from None
    if path.exists() and not path.is_dir():
        raise UsageError(f"--{name} {path} is a file, not a folder")


def at_most(value: float | None, name: str) -> None:
    if value is not None and value > LIMITS[name]:
        option = {"seed count": "seeds", "tabular critics": "critics"}.get(name, name)
        raise UsageError(f"--{option} must be at most {LIMITS[name]:,}, got {value:,}")


def finite(value: float | None, name: str) -> None:
    if value is not None and not math.isfinite(value):
        raise UsageError(f"--{name} must be a finite number, got {value}")


def show_value(v: Any) -> str:
    return "-".join(map(str, v)) if isinstance(v, (tuple, list)) else f"{v:g}" \
        if isinstance(v, float) else str(v)


def parse_seeds(text: str) -> list[int]:
    """`10` -> seeds 0..9; `3,7` -> exactly those."""
    values = parse_list(text, int, "seeds")
    if len(values) == 1 and "," not in text:
        if values[0] <= 0:
            raise UsageError(f"--seeds must be a positive count or a list, got {text}")
        at_most(values[0], "seed count")
        return list(range(values[0]))
    if any(v < 0 for v in values):
        raise UsageError(f"--seeds: seeds must be >= 0, got {text}")
    for v in values:
        at_most(v, "seeds")
    return values


def positive(values: list | None, name: str, strict: bool = True,
             limit: str | None = None) -> list | None:
    for v in values or []:
        if v < 0 or (strict and v == 0):
            raise UsageError(f"--{name} must be {'positive' if strict else '>= 0'}, got {v}")
        if limit or name in LIMITS:
            at_most(v, limit or name)
    return values


def positive_options(*named: tuple[str, float | None]) -> None:
    """Numeric options that must be positive (when given) and below their typo bound."""
    for name, value in named:
        finite(value, name)
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be positive, got {value:g}")
        at_most(value, name)


# SLURM options, shared by `soar run` and `soar collect-experts --backend slurm`
Parallel = Annotated[int | None, typer.Option(help="slurm: array tasks at once")]
Partition = Annotated[str | None, typer.Option(help="slurm: partition")]
TimeMin = Annotated[int | None, typer.Option(
    help="time limit per run in minutes (slurm default 1440; local: none); a run that hits it "
         "is requeued and resumes from its checkpoint")]
Cpus = Annotated[int | None, typer.Option(help="slurm: CPUs per run (default 1)")]
Gpus = Annotated[int | None, typer.Option(help="slurm: GPUs per run (default 0)")]
MemGb = Annotated[float | None, typer.Option(help="slurm: memory per run in GB")]
Account = Annotated[str | None, typer.Option(help="slurm: account")]
Qos = Annotated[str | None, typer.Option(help="slurm: QOS")]
Sbatch = Annotated[list[str] | None, typer.Option(
    help="slurm: extra #SBATCH line KEY=VALUE (repeatable), e.g. constraint=v100")]


def slurm_options(backend: str, parallel, partition, time_min, cpus, gpus, mem_gb, account, qos,
                  sbatch) -> Any:
    """Checked SLURM options (`SlurmOptions`); any of them without `--backend slurm` is an
    error."""
    from soar_cli.backends import SLURM_TIME_MIN, SlurmOptions, parse_sbatch

    positive_options(("parallel", parallel), ("time-min", time_min), ("cpus", cpus),
                     ("mem-gb", mem_gb))
    if gpus is not None and gpus < 0:
        raise UsageError(f"--gpus must be >= 0, got {gpus}")
    at_most(gpus, "gpus")
    slurm_only = [f"--{n}" for n, v in (("parallel", parallel), ("partition", partition),
                                        ("cpus", cpus), ("gpus", gpus), ("mem-gb", mem_gb),
                                        ("account", account), ("qos", qos), ("sbatch", sbatch))
                  if v is not None]
    if slurm_only and backend != "slurm":
        raise UsageError(f"{', '.join(slurm_only)}: only with --backend slurm")
    return SlurmOptions(partition=partition, time_min=time_min or SLURM_TIME_MIN, cpus=cpus or 1,
                        gpus=gpus or 0, mem_gb=mem_gb, account=account, qos=qos,
                        parallel=parallel, sbatch=parse_sbatch(sbatch))


def print_rows(title: str, columns: list[str], rows: list[list[str]]) -> None:
    """A table that never cuts a value: on a terminal a rich table whose cells fold; piped or
    redirected, tab-separated lines (a header, then one line per row) that tools can read."""
    if not out.is_terminal:
        print("\t".join(columns))
        for r in rows:
            print("\t".join(r))
        sys.stdout.flush()
        return
    t = Table(title=title)
    for col in columns:
        t.add_column(col, overflow="fold")
    for r in rows:
        t.add_row(*r)
    out.print(t)
