"""`soar report`: tables, figures and report.md from learning curves.

Needs only numpy, pandas, matplotlib (Agg, through ``Figure`` objects, so no pyplot state),
json and rich: a report can be made on a machine without torch or gymnasium.

This module holds the public API (``build_report``, ``print_summary``, ``ReportSummary``;
``load_results`` / ``load_scores`` are re-exported from soar_core.report.load); the tables are
in soar_core.report.tables, report.md in soar_core.report.markdown, the figures in
soar_core.report.figures.

Definitions used throughout (also written into report.md):

* Normalisation: ``d4rl`` = (R - random) / (expert - random) (default), ``expert`` = R / expert
  (the paper's plots). Envs without reference scores are reported on raw returns ("raw").
* Final score of a run = mean deterministic return over its last 10% of (non-NaN) evaluations,
  at least the last one (ceil(0.1 n) points), which averages out evaluation noise at the end.
* A run is *complete* when it reached the step budget of its config.json or its status.json
  says done; for tables without that information, when its last evaluation is at >= 95% of the
  longest run of the same env and method. Partial runs are drawn in the learning curves but
  left out of final scores, sample efficiency and the across-env average (they would compare
  different budgets). A method with no complete run yet falls back to the 95% rule (noted).
* Seed-mean curves put the seeds of a method on the union of their evaluation steps by linear
  interpolation (no extrapolation); learning-curve bands are 95% percentile-bootstrap intervals
  of the seed mean (seeds resampled; none below 3 seeds), after an optional moving average
  (``smooth``, soar_core.report.figures); aggregate intervals are stratified bootstrap percentile
  intervals (soar_core.report.stats).
* Sample efficiency: target = the baseline's final normalised return (last point of its
  seed-mean curve, or of the across-env average for ``all``); steps = first crossing with linear
  interpolation between evaluations. The ``--threshold`` variant (target = threshold on the
  normalised scale: threshold x expert for ``expert``) is written to
  ``tables/steps_to_threshold.csv`` with the same columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from soar_core.files import atomic_write_csv, atomic_write_text
from soar_core.report.data import _prepare
from soar_core.report.figures import draw_figures, figure_captions
from soar_core.report.load import NORMALIZATIONS, _clean, _resolve_scores, load_results, load_scores
from soar_core.report.markdown import _fmt_cell, _missing_notes, _write_empty, _write_report_md
from soar_core.report.reference import label as reference_label
from soar_core.report.reference import legend_name, load_reference
from soar_core.report.style import _fmt_steps as _fmt_steps  # re-exported (tests use it
from soar_core.report.tables import (
    FINAL_COLUMNS,
    POI_COLUMNS,
    SE_COLUMNS,
    _ablation_table,
    _final_scores_table,
    _poi_table,
    _sample_efficiency_tables,
)
from soar_core.report.vs_reference import (
    paper_only_frame,
    reference_curves,
    sentences,
    vs_reference_table,
)

__all__ = ["ReportSummary", "build_report", "load_results", "load_scores", "print_summary"]
# ----------------------------------------------------------------------------- summary


@dataclass
class ReportSummary:
    """What build_report wrote; the CLI decides its exit code from ``n_runs`` / ``warnings``."""

    out: Path
    figures: list[Path] = field(default_factory=list)
    tables: dict[str, Path] = field(default_factory=dict)
    final_scores: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=FINAL_COLUMNS))
    sample_efficiency: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=SE_COLUMNS)
    )
    warnings: list[str] = field(default_factory=list)
    report_md: Path | None = None
    n_runs: int = 0
    normalization: str = "d4rl"

    @property
    def empty(self) -> bool:
        """True when there was nothing to report."""
        return self.n_runs == 0
# ----------------------------------------------------------------------------- entry point


def build_report(
    inputs: Sequence[Path],
    out: Path,
    normalize: str | None = None,
    threshold: float = 0.9,
    scores_file: Path | None = None,
    expert_dir: Path = Path("expert_data"),
    n_boot: int = 2000,
    seed: int = 0,
    reference: str | Path | None = None,
    envs: Sequence[str] | None = None,
    algos: Sequence[str] | None = None,
    smooth: int | None = None,
) -> ReportSummary:
    """Write report.md, tables/*.csv and figures/*.{png,pdf} under ``out``.

    `reference` (`paper` or a table in its format) draws the matching reference curve beside
    each of ours and writes tables/vs_reference.csv; with no inputs, the reference's own runs
    are reported (its main grid), normalised by its experts. `envs` / `algos` filter the rows.
    `normalize=None` is d4rl for the tables with learning curves on raw returns; a named
    normalisation draws them normalised too. `smooth`: moving-average window of the curves in
    evaluations (0 = raw, None = a default for the curves' length).
    Raises ValueError (one line) for impossible options; bad or partial data never raises:
    it is described in report.md and in ``summary.warnings``.
    """
    mode = str(normalize or "d4rl").lower()
    if mode not in NORMALIZATIONS:
        raise ValueError(f"unknown normalization {normalize!r}; choose one of d4rl, expert")
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold must be a number in (0, 1], got {threshold!r}") from None
    if not (0.0 < threshold <= 1.0):
        raise ValueError(f"threshold must be in (0, 1], got {threshold:g}")
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    n_boot = int(n_boot)
    if smooth is not None and int(smooth) < 0:
        raise ValueError(f"smooth must be 0 (raw) or a number of evaluations, got {smooth}")
    out = Path(out)
    inputs = [Path(p) for p in inputs]
    out.mkdir(parents=True, exist_ok=True)
    ref = load_reference(reference) if reference is not None else None
    if not inputs and ref is not None:  # the reference's own figures, from its data alone
        warnings: list[str] = []
        frame = _clean(paper_only_frame(ref, list(envs or []), list(algos or [])), warnings)
        expert_dir = out / ".no-expert-data"  # its experts, carried by the rows
        ref = None
    else:
        frame, warnings = load_results(inputs)
    if len(frame) and envs:
        frame = frame[frame["env"].isin(list(envs))]
    if len(frame) and algos:
        frame = frame[frame["algo"].isin(list(algos))]
    scores, sources, score_warn = _resolve_scores(
        frame["env"].unique() if len(frame) else [], expert_dir, scores_file, frame
    )
    warnings += score_warn
    summary = ReportSummary(out=out, warnings=warnings, normalization=mode)
    valid = frame[frame["det_return"].notna()] if len(frame) else frame
    tables_dir = out / "tables"
    if valid.empty:
        if len(frame):
            warnings.append(f"all {len(frame)} row(s) have NaN det_return")
        for name, cols in (
            ("final_scores", FINAL_COLUMNS), ("sample_efficiency", SE_COLUMNS),
            ("steps_to_threshold", SE_COLUMNS), ("probability_of_improvement", POI_COLUMNS),
        ):  # fmt: skip
            path = tables_dir / f"{name}.csv"
            atomic_write_csv(path, pd.DataFrame(columns=cols))
            summary.tables[name] = path
        summary.report_md = _write_empty(out, inputs, warnings, mode)
        return summary

    data = _prepare(frame, scores, sources, mode, warnings)
    final = _final_scores_table(data, n_boot, seed)
    se, th = _sample_efficiency_tables(data, threshold, n_boot, seed)
    poi = _poi_table(data, n_boot, seed)
    abl = _ablation_table(data)
    tables = {
        "final_scores": final,
        "sample_efficiency": se,
        "steps_to_threshold": th,
        "probability_of_improvement": poi,
        "ablation": abl,
    }
    for name, table in tables.items():
        if name == "ablation" and table.empty:
            continue
        path = tables_dir / f"{name}.csv"
        atomic_write_csv(path, table)
        summary.tables[name] = path

    refcurves = reference_curves(data, ref) if ref is not None else None
    vs_lines: list[str] = []
    if refcurves is not None:
        vs = vs_reference_table(data, refcurves)
        path = tables_dir / "vs_reference.csv"
        atomic_write_csv(path, vs)
        summary.tables["vs_reference"] = path
        tables["vs_reference"] = vs
        vs_lines = sentences(vs) or ["No run here has a matching reference configuration."]
    normalized = normalize is not None
    figures = draw_figures(data, final, poi, abl, out / "figures", n_boot, seed, warnings,
                           refcurves, smooth=smooth, normalized=normalized,
                           ref_name=legend_name(reference) if reference is not None else "")

    load_warnings = list(warnings)
    notes = _missing_notes(data, se, th)
    counts = (data.runs_table.groupby(["env", "method"]).size() if len(data.runs_table)
              else pd.Series(dtype=int))
    few = [f"{e}/{m} ({n})" for (e, m), n in counts.items() if n < 3]
    if few:
        notes.append("fewer than 3 seeds, so their intervals are not meaningful: "
                     + ", ".join(few))
    summary.report_md = _write_report_md(
        out, data, inputs, tables, figures, threshold, notes, load_warnings,
        figure_captions(data, smooth, normalized),
    )
    if vs_lines:
        text = summary.report_md.read_text() + (
            f"\n## Against the reference ({reference_label(reference)})\n\nThe grey lines in the learning "
            f"curves are the matching reference runs (mean +- std over their seeds), shifted onto "
            f"soar's step axis; `tables/vs_reference.csv` compares them every 50k steps.\n\n"
            + "\n".join(f"- {line}" for line in vs_lines) + "\n")
        atomic_write_text(summary.report_md, text)
    summary.figures = [p for ps in figures.values() for p in ps]
    summary.final_scores = final
    summary.sample_efficiency = se
    summary.warnings = load_warnings + notes
    summary.n_runs = len(data.runs)
    return summary


def print_summary(summary: ReportSummary, console: Any) -> None:
    """Print the final scores and sample efficiency as rich tables, then the warnings."""
    from rich.table import Table

    def table_of(df: pd.DataFrame, title: str, step_cols: Sequence[str] = ()) -> Table:
        t = Table(title=title, title_justify="left")
        for c in df.columns:
            numeric = pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
            t.add_column(str(c), justify="right" if numeric else "left")
        for row in df.itertuples(index=False):
            t.add_row(*[_fmt_cell(v, c in step_cols) for c, v in zip(df.columns, row, strict=True)])
        return t

    if summary.empty:
        console.print(f"[yellow]Nothing to report[/yellow]; see {summary.report_md}")
    else:
        console.print(
            table_of(summary.final_scores, f"Final scores ({summary.normalization} normalisation)")
        )
        if summary.sample_efficiency.empty:
            console.print("No X+soar / X pair: no sample-efficiency table.")
        else:
            console.print(
                table_of(
                    summary.sample_efficiency,
                    "Sample efficiency (steps_method / steps_baseline to the baseline's final)",
                    step_cols=["steps_baseline", "steps_method"],
                )
            )
    if summary.warnings:
        n = len(summary.warnings)
        console.print(f"[yellow]{n} note(s) on missing or partial data:[/yellow]")
        for w in summary.warnings:
            console.print(f"  - {w}", markup=False, highlight=False)
    console.print(f"Report: {summary.report_md}", markup=False)
    if summary.figures:
        console.print(f"Figures: {len(summary.figures)} file(s) under {summary.out / 'figures'}",
                      markup=False)  # fmt: skip
