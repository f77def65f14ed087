"""The `soar` command line: run sweeps, collect experts, report, list, status."""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from soar_core.envs import ENVIRONMENTS, TABULAR_ENVS, env_info
from soar_core.errors import SoarError, UsageError
from soar_core.experts import DEFAULT_ROOT, read_meta
from soar_core.methods import METHODS, algorithm_names, parse_algo

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="soar: run, sweep and report optimistic imitation learning (IL-SOAR).")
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
    return values


def parse_seeds(text: str) -> list[int]:
    """`10` -> seeds 0..9; `3,7` -> exactly those."""
    values = parse_list(text, int, "seeds")
    if len(values) == 1 and "," not in text:
        if values[0] <= 0:
            raise UsageError(f"--seeds must be a positive count or a list, got {text}")
        return list(range(values[0]))
    if any(v < 0 for v in values):
        raise UsageError(f"--seeds: seeds must be >= 0, got {text}")
    return values


def positive(values: list | None, name: str, strict: bool = True) -> list | None:
    for v in values or []:
        if v < 0 or (strict and v == 0):
            raise UsageError(f"--{name} must be {'positive' if strict else '>= 0'}, got {v}")
    return values


# ---------------------------------------------------------------------------------- run
@app.command()
@one_line_errors
def run(
    algos: Annotated[str, typer.Option(help="comma-separated, e.g. ml-irl,ml-irl+soar")],
    envs: Annotated[str, typer.Option(help="comma-separated Gymnasium ids")],
    seeds: Annotated[str, typer.Option(help="a count (10 = seeds 0..9) or a list (3,7)")] = "1",
    steps: Annotated[int | None, typer.Option(help="policy-phase env steps per run")] = None,
    experts: Annotated[str, typer.Option(help="expert demonstrations used (list = grid axis)")] = "16",
    critics: Annotated[str | None, typer.Option(help="L for +soar methods (list = grid axis)")] = None,
    clip: Annotated[str | None, typer.Option(help="sigma for +soar methods (list = grid axis)")] = None,
    backend: Annotated[str, typer.Option(help="local (processes) | debug (in-process)")] = "local",
    workers: Annotated[int | None, typer.Option(help="runs at once (default: CPU cores)")] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="results folder")] = Path("results"),
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda")] = "auto",
    dry_run: Annotated[bool, typer.Option(help="print the grid and exit")] = False,
    force: Annotated[bool, typer.Option(help="rerun finished runs")] = False,
) -> None:
    """Run the grid algos x envs x seeds; re-running skips finished runs."""
    from soar_cli.sweep import BACKENDS, expand_grid, run_sweep

    if backend not in BACKENDS:
        raise UsageError(f"--backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    if steps is not None and steps <= 0:
        raise UsageError(f"--steps must be positive, got {steps}")
    if workers is not None and workers <= 0:
        raise UsageError(f"--workers must be positive, got {workers}")
    algo_list = parse_list(algos, str, "algos")
    env_list = parse_list(envs, str, "envs")
    for a in algo_list:
        parse_algo(a)
    for e in env_list:
        env_info(e)
    jobs = expand_grid(algo_list, env_list, parse_seeds(seeds), steps,
                       positive(parse_list(experts, int, "experts"), "experts"),
                       positive(parse_list(critics, int, "critics"), "critics"),
                       positive(parse_list(clip, float, "clip"), "clip", strict=False),
                       out_dir, device)
    if dry_run:
        t = Table(title=f"{len(jobs)} job(s) -> {out_dir}")
        for col in ("env", "algo", "seed", "steps", "L", "sigma", "experts", "run"):
            t.add_column(col)
        for j in jobs:
            c = j.cfg
            t.add_row(c.env, c.algo, str(c.seed), str(c.steps), str(c.sac.critics),
                      f"{c.sac.clip:g}", str(c.experts), c.dirname())
        out.print(t)
        out.print(f"{len(jobs)} jobs")
        return
    res = run_sweep(jobs, backend, workers or os.cpu_count() or 1, force, expert_dir, err)
    if res["failed"] or res["running"] or res["pending"]:
        raise SoarError(f"{res['failed']} of {len(jobs)} run(s) failed or did not finish; "
                        f"see the log paths above")


# ------------------------------------------------------------------------ collect-experts
@app.command("collect-experts")
@one_line_errors
def collect_experts(
    envs: Annotated[str, typer.Option(help="comma-separated Gymnasium ids")],
    steps: Annotated[int | None, typer.Option(help="SAC training steps (default: the paper's)")] = None,
    episodes: Annotated[int, typer.Option(help="mean-action demonstrations to save")] = 64,
    seed: Annotated[int, typer.Option()] = 0,
    out_dir: Annotated[Path, typer.Option("--out", help="expert data folder")] = DEFAULT_ROOT,
    force: Annotated[bool, typer.Option(help="replace an existing dataset")] = False,
) -> None:
    """Train plain SAC on the true reward and record demonstrations with their returns."""
    from soar_core.collect import collect_expert

    if steps is not None and steps <= 0:
        raise UsageError(f"--steps must be positive, got {steps}")
    if episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    env_list = parse_list(envs, str, "envs")
    for e in env_list:
        env_info(e)
    for e in env_list:
        err.print(f"training an expert for {e} ...")

        def show(row, e=e):
            err.print(f"  {e} step {row['step']}: det return {row['det_return']:.1f}")

        data = collect_expert(e, steps, episodes, seed, out_dir, force, show)
        m = data.meta
        out.print(f"{e}: {data.episodes} episodes, expert {m['expert_return']:.1f} "
                  f"(stochastic {m['expert_stochastic_return']:.1f}), random {m['random_return']:.1f}"
                  f" -> {out_dir / e}")


# --------------------------------------------------------------------------------- list
def expert_entries(root: Path) -> list[dict]:
    rows = []
    for env in ENVIRONMENTS:
        meta = read_meta(env, root)
        if meta is not None:
            size = sum(f.stat().st_size for f in (root / env).glob("*") if f.is_file())
            rows.append({"env": env, "episodes": meta.get("episodes"),
                         "expert_return": meta.get("expert_return"),
                         "random_return": meta.get("random_return"),
                         "path": str(root / env), "bytes": size})
    return rows


@app.command("list")
@one_line_errors
def list_(
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object, for scripts")] = False,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
) -> None:
    """Algorithms, environments, presets and the expert data present."""
    from soar_core.config import env_preset

    methods = [{"name": n, "description": m.description, "state_only": m.state_only,
                "soar": m.soar_applies, "clip_presets": m.clip_presets,
                "default_clip": m.default_clip} for n, m in METHODS.items()]
    envs = [{"id": i.env_id, "obs_dim": i.obs_dim, "act_dim": i.act_dim, "horizon": i.horizon,
             "default_steps": i.default_steps, "cheap": i.cheap, "preset": env_preset(i.env_id)}
            for i in ENVIRONMENTS.values()]
    experts = expert_entries(expert_dir)
    if as_json:
        print(json.dumps({"algorithms": algorithm_names(), "methods": methods,
                          "environments": list(ENVIRONMENTS) + list(TABULAR_ENVS),
                          "environment_info": envs, "experts": experts}, default=str))
        return
    t = Table(title="algorithms")
    for col in ("name", "reward", "+soar", "sigma presets", "what"):
        t.add_column(col)
    for m in methods:
        kind = {True: "state-only", False: "state-action", None: "-"}[m["state_only"]]
        presets = ", ".join(f"{k.split('-')[0]} {v:g}" for k, v in m["clip_presets"].items())
        t.add_row(m["name"], kind, "yes" if m["soar"] else "no", presets or f"{m['default_clip']:g}",
                  m["description"])
    out.print(t)
    t = Table(title="environments")
    for col in ("id", "obs", "act", "T", "default steps", "expert data"):
        t.add_column(col)
    have = {e["env"]: e for e in experts}
    for e in envs:
        x = have.get(e["id"])
        data = (f"{x['episodes']} eps, return {x['expert_return']:.1f} (random "
                f"{x['random_return']:.1f}), {x['bytes'] / 1e6:.1f} MB") if x else "-"
        t.add_row(e["id"], str(e["obs_dim"]), str(e["act_dim"]), str(e["horizon"]),
                  f"{e['default_steps']:,}", data)
    out.print(t)


# ------------------------------------------------------------------------------- report
@app.command()
@one_line_errors
def report(
    inputs: Annotated[list[Path] | None, typer.Argument(help="results folders or tables")] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="report folder")] = Path("report"),
    normalize: Annotated[str, typer.Option(help="d4rl | expert")] = "d4rl",
    threshold: Annotated[float, typer.Option(help="fraction of expert return to reach")] = 0.9,
    scores: Annotated[Path | None, typer.Option(help="CSV/parquet: env, expert_return, "
                                                     "random_return")] = None,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
    n_boot: Annotated[int, typer.Option(help="bootstrap resamples")] = 2000,
) -> None:
    """Figures, tables and report.md from learning curves (`soar analyze` is the same)."""
    from soar_core.report import build_report, print_summary

    paths = inputs or [Path("results")]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise UsageError(f"no such results folder or table: {', '.join(missing)}")
    try:
        summary = build_report(paths, out_dir, normalize, threshold, scores, expert_dir, n_boot)
    except ValueError as e:
        raise UsageError(str(e).splitlines()[0]) from None
    print_summary(summary, out)
    if summary.empty:
        raise SoarError(f"nothing to report in {', '.join(map(str, paths))}")
    out.print(f"report: {summary.report_md}")


app.command("analyze", help="Same as `soar report`.")(report)


# ------------------------------------------------------------------------------- status
@app.command()
@one_line_errors
def status(results: Annotated[Path, typer.Argument(help="results folder")] = Path("results")) -> None:
    """Done / running / failed / pending runs of a sweep (e.g. one running elsewhere)."""
    from soar_cli.sweep import counts, outcome_table

    if not results.is_dir():
        raise SoarError(f"no results folder at {results}")
    dirs = sorted(p.parent for p in results.glob("*/config.json"))
    out.print(outcome_table(dirs, f"{results}"))
    out.print(" / ".join(f"{k} {v}" for k, v in counts(dirs).items()))


def main() -> None:
    try:
        app()
    except SoarError as e:  # anything raised outside a command body
        err.print(f"error: {e}")
        sys.exit(e.exit_code)


if __name__ == "__main__":
    main()
