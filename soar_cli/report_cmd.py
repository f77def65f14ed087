"""`soar report` (alias `analyze`): tables, figures and report.md from run folders."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from soar_cli.common import DEFAULT_ROOT, at_most, finite, folder_option, one_line_errors, out, parse_list
from soar_cli.studies import part_needs_study
from soar_core.errors import SoarError, UsageError


# ------------------------------------------------------------------------------- report
@one_line_errors
def report(
    inputs: Annotated[list[Path] | None, typer.Argument(help="results folders or tables")] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="report folder")] = Path("report"),
    normalize: Annotated[str | None, typer.Option(
        help="d4rl | expert (tables: d4rl when not given; given: learning curves too)")] = None,
    threshold: Annotated[float, typer.Option(help="fraction of expert return to reach")] = 0.9,
    scores: Annotated[Path | None, typer.Option(help="CSV/parquet: env, expert_return, "
                                                     "random_return")] = None,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
    n_boot: Annotated[int, typer.Option(help="bootstrap resamples")] = 2000,
    reference: Annotated[str | None, typer.Option(
        help="paper (the paper's released curves, shipped) or a table in that format: drawn "
             "beside ours, tables/vs_reference.csv; with no results, its own figures")] = None,
    envs: Annotated[str | None, typer.Option(help="only these envs (comma-separated)")] = None,
    algos: Annotated[str | None, typer.Option(help="only these algorithms")] = None,
    smooth: Annotated[int | None, typer.Option(
        help="moving average of the curves over K evaluations (0 = raw; default: about 1/20 "
             "of the longest curve)")] = None,
    study: Annotated[Path | None, typer.Option(
        help="report the runs this study file plans (those started so far), instead of "
             "results folders")] = None,
    part: Annotated[str | None, typer.Option(
        help="with --study: only these of its parts (comma-separated names)")] = None,
) -> None:
    """Figures, tables and report.md from learning curves (`soar analyze` is the same)."""
    folder_option(out_dir, "out")
    finite(threshold, "threshold")
    if not 0 < threshold <= 2:
        raise UsageError(f"--threshold must be in (0, 2], got {threshold}")
    if n_boot < 1:
        raise UsageError(f"--n-boot must be positive, got {n_boot}")
    at_most(n_boot, "n-boot")
    if smooth is not None and smooth < 0:
        raise UsageError(f"--smooth must be 0 (raw) or a number of evaluations, got {smooth}")
    part_needs_study(study, part)
    if study is not None and inputs:
        raise UsageError("give results folders or --study, not both")
    if study is not None:
        inputs = _study_inputs(study, part)
    from soar_core.report.build import build_report, print_summary

    paths = inputs or ([] if reference else [Path("results")])
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise UsageError(f"no such results folder or table: {', '.join(missing)}")
    try:
        summary = build_report(paths, out_dir, normalize, threshold, scores, expert_dir, n_boot,
                               reference=reference, envs=parse_list(envs, str, "envs"),
                               algos=parse_list(algos, str, "algos"), smooth=smooth)
    except ValueError as e:
        raise UsageError(str(e).splitlines()[0]) from None
    print_summary(summary, out)
    if summary.empty:
        raise SoarError(f"nothing to report in {', '.join(map(str, paths)) or reference}")
    out.print(f"report: {summary.report_md}")


def _study_inputs(study: Path, part: str | None) -> list[Path]:
    """The planned run folders of the study's parts that have started (a curve on disk)."""
    from soar_cli.run_cmd import study_plan

    planned = list(study_plan(study, parse_list(part, str, "part")))
    started = [d for d in planned if (d / "curve.parquet").exists()]
    if not started:
        raise SoarError(f"--study {study}: none of its {len(planned)} planned runs has started "
                        "(no curve.parquet in their folders): nothing to report")
    out.print(f"--study {study}" + (f" --part {part}" if part else "")
              + f": {len(started)} of {len(planned)} planned runs have started", highlight=False,
              soft_wrap=True)
    return started
