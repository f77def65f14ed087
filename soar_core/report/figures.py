"""Figures of `soar report`: bands and smoothing, and one ``*_figure`` builder per figure
(returning the matplotlib ``Figure``, so tests can read its lines), each saved as PNG and PDF by
``draw_figures``; the palette, styles and layout are in soar_core.report.style.

Choices, following rliable, seaborn and the figures of RL papers:

* colour: one Okabe-Ito hue per base method; ``X+soar`` the same hue darker with its own dashes;
  further variants of one method (critic reward, L, sigma...) a sibling hue, another marker and
  another dash; the paper's curves one grey per method.
* bands: 95% percentile bootstrap interval of the seed mean (resampling seeds; per env, so the
  bootstrap is stratified in the across-env average). A percentile band of a mean never leaves
  the range of the seeds' values, unlike a t band from 3 seeds. Fewer than 3 seeds: each seed
  as a thin line and no band.
* smoothing: a centred moving average over K evaluations of each seed before the mean and the
  band (``--smooth K``; default about a twentieth of the curve; 0 = raw), the raw seed mean
  drawn faint behind.

Uses matplotlib through ``Figure`` objects on the Agg canvas (no pyplot state), so a report
can be drawn on a machine without a display, torch or gymnasium.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.colors
import matplotlib.lines
import matplotlib.ticker
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from soar_core.report.data import _curve_matrix, _Data, _env_average_parts, _fmt_num, _interp_rows
from soar_core.report.load import TABULAR_ENV
from soar_core.report.style import (
    FIGURE_BOOT,
    MIN_BAND_SEEDS,
    PALETTE,
    PAPER_GREYS,
    RC,
    SMOOTH_FRACTION,
    SOAR_MARKERS,
    SOAR_STYLES,
    _darker,
    _n_label,
    _new_figure,
    _panels,
    _save_figure,
    _shared_legend,
    _sibling,
    _steps_axis,
    _styles,
    _wrap,
    legend_labels,
)

# ----------------------------------------------------------------------------- curves


def smooth_values(values: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average over k evaluations (k <= 1: a copy); at the ends the mean of the
    evaluations the window holds, so a curve keeps its first and last step without padding.
    NaN evaluations are skipped, not spread."""
    v = np.asarray(values, dtype=float)
    if k <= 1 or v.size < 2:
        return v.copy()
    ok = np.isfinite(v)
    kernel = np.ones(int(k))
    # the centred part of the full convolution: `mode="same"` would return max(k, n) values, so
    # a run with fewer evaluations than the window (one just started) would grow to k of them
    at = slice((int(k) - 1) // 2, (int(k) - 1) // 2 + v.size)
    num = np.convolve(np.where(ok, v, 0.0), kernel, mode="full")[at]
    den = np.convolve(ok.astype(float), kernel, mode="full")[at]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def resolve_smooth(data: _Data, smooth: int | None) -> int:
    """The window actually used: ``smooth`` when given (0 and 1 = raw), else an odd window of
    about 1/20 of the longest non-tabular curve (curves of fewer than 20 evaluations stay raw)."""
    if smooth is not None:
        if int(smooth) < 0:
            raise ValueError(f"smooth must be 0 (raw) or a number of evaluations, got {smooth}")
        return int(smooth) if int(smooth) > 1 else 0
    n = max((r.steps.size for (e, _, _), r in data.runs.items() if e != TABULAR_ENV), default=0)
    k = 2 * (n // SMOOTH_FRACTION) + 1
    return k if k > 1 else 0


def _smoothed(data: _Data, k: int) -> _Data:
    """A view of ``data`` whose runs are smoothed over k evaluations (tabular runs untouched)."""
    if k <= 1:
        return data
    runs = {key: r if r.env == TABULAR_ENV else dataclasses.replace(
        r, raw=smooth_values(r.raw, k), score=smooth_values(r.score, k))
        for key, r in data.runs.items()}  # fmt: skip
    return dataclasses.replace(data, runs=runs)


def bootstrap_reps(matrix: np.ndarray, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """(n_boot, G) seed means from resampling the rows (seeds) of ``matrix`` (n, G) with
    replacement; NaN (a seed without an evaluation there) is left out of that column's mean."""
    present = np.isfinite(matrix)
    x = np.where(present, matrix, 0.0)
    n = matrix.shape[0]
    counts = rng.multinomial(n, np.full(n, 1.0 / n), size=n_boot).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (counts @ x) / (counts @ present)


def bootstrap_band(matrix: np.ndarray, n_boot: int = FIGURE_BOOT, seed: int = 0,
                   alpha: float = 0.05
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Seed mean and its 95% percentile-bootstrap band per column, and the seeds per column.

    Columns with fewer than ``MIN_BAND_SEEDS`` seeds get no band (NaN). A percentile interval of
    resampled means lies within [min, max] of the column's values, so the band is bounded.
    """
    n = np.sum(np.isfinite(matrix), axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.where(n > 0, np.nansum(matrix, axis=0) / np.maximum(n, 1), np.nan)
    lo = np.full(matrix.shape[1], np.nan)
    hi = lo.copy()
    cols = n >= MIN_BAND_SEEDS
    if cols.any():
        reps = bootstrap_reps(matrix[:, cols], n_boot, np.random.default_rng(seed))
        lo[cols], hi[cols] = np.nanquantile(reps, [alpha / 2, 1 - alpha / 2], axis=0)
    return mean, lo, hi, n


def _value_label(data: _Data, env: str, normalized: bool) -> str:
    norm = data.norms[env]
    if normalized and norm.scored:
        return f"{norm.label}-normalised return"
    return "return (raw)"


def _smooth_note(k: int, faint: bool = True) -> str:
    if k <= 1:
        return "raw, unsmoothed"
    return f"moving average over {k} evaluations" + (" (raw mean faint)" if faint else "")


def learning_curves_figure(data: _Data,
                           refcurves: dict[tuple[str, str], pd.DataFrame] | None = None,
                           smooth: int = 0, normalized: bool = False,
                           ref_name: str = "paper") -> Figure | None:
    """(a) one panel per env: seed mean of the (smoothed) deterministic return with a 95%
    bootstrap band, or thin seed lines below 3 seeds; the raw mean faint behind when smoothed;
    with ``refcurves`` the paper's curve of the same configuration, one grey per method."""
    envs = data.envs(tabular=False)
    if not envs:
        return None
    value = "score" if normalized else "raw"
    styles, labels = _styles(data), legend_labels(data)
    sm = _smoothed(data, smooth)
    # one env: a figure-sized axes with the legend below, not a small one in a wide canvas
    fig, axes, spare = _panels(len(envs), *((5.2, 3.4) if len(envs) == 1 else (3.2, 2.5)))
    handles: dict[str, Any] = {}
    counts: dict[str, list[int]] = {}
    ref: dict[str, Any] = {}
    greys: dict[str, str] = {}
    lines: dict[str, Any] = {}
    partials: dict[str, list[int]] = {}
    unfinished: dict[str, list[bool]] = {}  # per panel: a mean over provisional seeds
    for ax, env in zip(axes, envs, strict=True):
        norm = data.norms[env] if normalized else None
        drawn_ref: set[tuple] = set()
        top = float(data.df.loc[data.df["env"] == env, "step"].max())
        methods = data.methods_in(env)
        for m in methods:
            # the mean and band over the complete seeds (a seed mean over a set of seeds that
            # changes along the curve jumps where a partial one ends); partial seeds drawn
            # dotted beside it, or in the mean where no seed is complete yet
            every_run = sm.group(env, m)
            done = [r for r in every_run if r.complete]
            runs, partial = (done, [r for r in every_run if not r.complete]) if done \
                else (every_run, [])
            grid, mat = _curve_matrix(runs, common=False, value=value)
            if not grid.size:
                continue
            st = styles[m]
            mean, lo, hi, n = bootstrap_band(mat, seed=len(handles))
            kw = {"color": st["color"], "ls": st["linestyle"]}
            for r in partial:
                ax.plot(r.steps, getattr(r, value), color=st["color"], ls=":", lw=0.8,
                        alpha=0.6, zorder=2, gid=f"partial|{m}|{r.seed}")
            if smooth > 1:
                seeds = {r.seed for r in runs}
                _, raw_mat = _curve_matrix([r for r in data.group(env, m) if r.seed in seeds],
                                           common=False, value=value)
                raw_mean = np.nanmean(raw_mat, axis=0) if raw_mat.size else raw_mat
                ax.plot(grid, raw_mean, color=st["color"], lw=0.6, alpha=0.3, zorder=1,
                        gid=f"raw|{m}")
            if len(runs) < MIN_BAND_SEEDS and len(runs) > 1:
                for r, row in zip(runs, mat, strict=True):
                    ax.plot(grid, row, color=st["color"], ls=st["linestyle"], lw=0.6, alpha=0.7,
                            zorder=2, gid=f"seed|{m}|{r.seed}")
            elif np.isfinite(lo).any():
                ax.fill_between(grid, lo, hi, where=np.isfinite(lo), color=st["color"],
                                alpha=0.14, lw=0, zorder=1, gid=f"band|{m}")
            every = max(1, grid.size // 6)
            (line,) = ax.plot(grid, mean, **kw, lw=1.5, zorder=3, marker=st["marker"], ms=3.5,
                              markevery=(min(grid.size - 1, st["variant"] * max(1, every // 3)),
                                         every), gid=f"mean|{m}")  # fmt: skip
            handles.setdefault(m, line)
            counts.setdefault(m, []).append(len(runs))
            partials.setdefault(m, []).append(len(partial))
            unfinished.setdefault(m, []).append(any(r.provisional for r in runs))
            rc = (refcurves or {}).get((env, m))
            if rc is None or not len(rc):
                continue
            rc = rc[rc["step"] <= 1.15 * top]  # over our steps (and a little more), not beyond
            key = (tuple(rc["step"]), tuple(rc["mean"]))
            if key in drawn_ref:
                continue  # variants of one method share the paper's curve: drawn once
            drawn_ref.add(key)
            algo = str(data.info[m]["algo"])
            name = f"{ref_name}: {algo}"
            if name in lines and lines[name] != key:
                name = f"{ref_name}: {labels[m]}"
            lines[name] = key
            grey = greys.setdefault(name, PAPER_GREYS[len(greys) % len(PAPER_GREYS)])
            x = rc["step"].to_numpy(float)
            mu = smooth_values(rc["mean"].to_numpy(float), smooth)
            sd = smooth_values(rc["std"].fillna(0.0).to_numpy(float), smooth)
            if norm is not None:
                mu, sd = norm(mu), sd / norm.scale
            (rline,) = ax.plot(x, mu, color=grey, lw=1.1,
                               ls="--" if data.info[m]["soar"] else "-", zorder=2,
                               gid=f"paper|{name}")
            ax.fill_between(x, mu - sd, mu + sd, color=grey, alpha=0.06, lw=0, zorder=0,
                            gid=f"paperband|{name}")
            ref.setdefault(name + " (mean ± std)", rline)
        if env in data.scores:
            e, r = data.scores[env]
            f = norm if norm is not None else (lambda v: v)
            ref["expert"] = ax.axhline(float(f(e)), color="0.2", ls=":", lw=0.9, zorder=0)
            if math.isfinite(r):
                ref["random"] = ax.axhline(float(f(r)), color="0.6", ls=":", lw=0.9, zorder=0)
        ax.set_title(env)
        ax.set_xlabel("policy-phase env steps")
        ax.set_ylabel(_value_label(data, env, normalized))
        _steps_axis(ax)
    def mean_of(m: str) -> str:  # a mean over unfinished runs says so (the report's word)
        if all(unfinished[m]):
            return " provisional"
        return ", provisional in some envs" if any(unfinished[m]) else ""

    entries = {f"{labels[m]} ({_n_label(counts[m])}{mean_of(m)}"
               + (f", +{max(partials[m])} partial" if max(partials[m]) else "") + ")": handles[m]
               for m in data.methods if m in handles}
    entries.update(ref)
    few = any(min(c) < MIN_BAND_SEEDS for c in counts.values())
    dotted = any(max(p) for p in partials.values())
    fig.suptitle("Learning curves: seed mean, 95% bootstrap CI of the mean"
                 + ("; thin lines = seeds where n < 3" if few else "")
                 + f"\n{_smooth_note(smooth)}"
                 + ("; dotted = partial runs (not in the mean)" if dotted else ""), fontsize=8.5)
    fig.tight_layout()
    _shared_legend(fig, entries, spare, title="method (seeds)")
    return fig


def _average_env_set(data: _Data, smooth_data: _Data, scored: list[str]
                     ) -> tuple[list[str], dict[str, Any], list[str]]:
    """Envs of the across-env average, the methods drawn (their parts) and those left out.

    The average is over one env set for every method drawn: all envs with scores when some
    method covers them all, else the largest set most methods share. A method that lacks one
    of them is left out (named in a note), never averaged over fewer envs."""
    parts = {}
    for m in data.methods:
        envs = [e for e in scored if m in data.methods_in(e)]
        p = _env_average_parts(smooth_data, m, envs)
        if p is not None:
            parts[m] = p
    if not parts:
        return [], {}, []
    cover = {m: set(p[2]) for m, p in parts.items()}
    best = max(cover.values(),
               key=lambda s: (sum(s <= c for c in cover.values()), len(s)))  # fmt: skip
    env_set = [e for e in scored if e in best]
    if any(c >= set(scored) for c in cover.values()):
        env_set = scored
    drawn = {}
    for m, c in cover.items():
        if set(env_set) <= c:
            drawn[m] = _env_average_parts(smooth_data, m, env_set)
    left = [m for m in data.methods if m in cover and m not in drawn]
    return env_set, drawn, left


def _runs_label(data: _Data, label: str, m: str, n: int) -> str:
    """A legend entry of final or averaged scores: the method, its runs, and whether they are
    provisional (no run of it has finished: the scores are its unfinished runs' so far)."""
    return (f"{label} ({n} run{'s' if n != 1 else ''}"
            + (", provisional" if data.provisional("all", m) else "") + ")")


def average_figure(data: _Data, n_boot: int, seed: int, smooth: int = 0,
                   notes: list[str] | None = None) -> Figure | None:
    """(b) across-env average of normalised return vs step (paper Figure 1 style), with a
    stratified bootstrap band (seeds resampled within each env)."""
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    if not scored:
        return None
    styles, labels = _styles(data), legend_labels(data)
    env_set, drawn, left = _average_env_set(data, _smoothed(data, smooth), scored)
    if not drawn:
        return None
    rng = np.random.default_rng(seed)
    fig = _new_figure(4.2, 3.0)
    ax = fig.subplots()
    entries: dict[str, Any] = {}
    for m, (grid, mats, _used) in drawn.items():
        mean = np.mean([mt.mean(axis=0) for mt in mats], axis=0)
        st = styles[m]
        n = sum(mt.shape[0] for mt in mats)
        if min(mt.shape[0] for mt in mats) >= MIN_BAND_SEEDS:
            boot = np.mean([bootstrap_reps(mt, min(n_boot, FIGURE_BOOT), rng) for mt in mats],
                           axis=0)
            lo, hi = np.quantile(boot, [0.025, 0.975], axis=0)
            ax.fill_between(grid, lo, hi, color=st["color"], alpha=0.14, lw=0, gid=f"band|{m}")
        every = max(1, grid.size // 6)
        (line,) = ax.plot(grid, mean, color=st["color"], ls=st["linestyle"], lw=1.5,
                          marker=st["marker"], ms=3.5, markevery=every, gid=f"mean|{m}")
        entries[_runs_label(data, labels[m], m, n)] = line
    entries["expert"] = ax.axhline(1.0, color="0.2", ls=":", lw=0.9)
    ax.set_xlabel("policy-phase env steps")
    ax.set_ylabel(f"mean {data.mode}-normalised return")
    ax.set_title(_wrap(f"Average over {len(env_set)} env(s): {', '.join(env_set)}", 70)
                 + f"\n95% stratified bootstrap CI; {_smooth_note(smooth, faint=False)}",
                 fontsize=8)
    _steps_axis(ax)
    note = None
    if left:  # named where the reader looks for the methods: as the legend's title
        note = "left out (not run on every env above): " + ", ".join(labels[m] for m in left)
        if notes is not None:
            notes.append(f"across-env average figure: {note}")
    fig.tight_layout()
    _shared_legend(fig, entries, ncol=1, title=_wrap(note, 60) if note else None)
    if note:
        fig.legends[0].get_title().set_gid("left-out")
    return fig


def _interval_panel(ax: Any, labels: list[str], pts, lows, highs, colors, markers) -> None:
    y = np.arange(len(labels))[::-1]
    for yi, p, lo, hi, c, mk in zip(y, pts, lows, highs, colors, markers, strict=True):
        ax.plot([lo, hi], [yi, yi], color=c, lw=3.5, alpha=0.55, solid_capstyle="butt")
        ax.plot([p], [yi], marker=mk, color=c, ms=5, mec="white", mew=0.5, ls="none")
    ax.set_yticks(y)
    ax.set_yticklabels(labels)
    ax.set_ylim(-0.7, len(labels) - 0.3)
    ax.grid(axis="y", visible=False)


def _rows_height(labels: Sequence[str]) -> float:
    return 0.9 + sum(0.16 + 0.12 * lab.count("\n") for lab in labels)


def iqm_figure(data: _Data, final: pd.DataFrame) -> Figure | None:
    """(c) IQM of final normalised scores over envs with stratified-bootstrap CIs."""
    agg = final[final["env"] == "all"]
    if agg.empty:
        return None
    styles, names = _styles(data), legend_labels(data)
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    methods = [m for m in data.methods if m in set(agg["method"])]
    agg = agg.set_index("method").loc[methods]
    n_env = {m: sum(m in data.methods_in(e) for e in scored) for m in methods}
    labels = [_wrap(f"{names[m]} ({n_env[m]}\u00a0env"  # nbsp: kept whole
                    + (", provisional" if data.provisional("all", m) else "") + ")", 40)
              for m in methods]  # provisional: no run of it has finished, not a final score
    fig = _new_figure(5.0, _rows_height(labels))
    ax = fig.subplots()
    _interval_panel(
        ax, labels, agg["iqm"], agg["ci_low"], agg["ci_high"],
        [styles[m]["color"] for m in methods], [styles[m]["marker"] for m in methods],
    )  # fmt: skip
    ax.axvline(1.0, color="0.2", ls=":", lw=0.9)
    ax.set_xlabel(f"IQM of final score ({data.mode}-normalised; 1 = expert)")
    ax.set_title("Final-score IQM, 95% stratified bootstrap CI")
    fig.tight_layout()
    return fig


def profile_taus(per: dict[str, list[np.ndarray]], n: int = 101) -> np.ndarray:
    """tau grid from the data: the range of all final scores, 5% margin on each side."""
    allv = np.concatenate([np.concatenate(ts) for ts in per.values()])
    lo, hi = float(np.min(allv)), float(np.max(allv))
    pad = 0.05 * (hi - lo) if hi > lo else max(0.05, 0.05 * abs(hi))
    return np.linspace(lo - pad, hi + pad, n)


def profile_figure(data: _Data, n_boot: int, seed: int) -> Figure | None:
    """(c') performance profiles: fraction of runs above each normalised final score."""
    from soar_core.report import stats
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    per = {m: [data.final_scores(e, m) for e in scored if m in data.methods_in(e)]
           for m in data.methods}
    per = {m: [t for t in ts if t.size] for m, ts in per.items()}
    per = {m: ts for m, ts in per.items() if ts}
    if not per:
        return None
    taus = profile_taus(per)
    styles, labels = _styles(data), legend_labels(data)
    fig = _new_figure(4.2, 3.0)
    ax = fig.subplots()
    entries: dict[str, Any] = {}
    for m, ts in per.items():
        frac, lo, hi = stats.performance_profile(ts, taus, n_boot=n_boot, seed=seed)
        st = styles[m]
        (line,) = ax.plot(taus, frac, color=st["color"], ls=st["linestyle"], lw=1.4,
                          marker=st["marker"], ms=3.5, markevery=max(1, taus.size // 6),
                          gid=f"mean|{m}")  # fmt: skip
        if sum(t.size for t in ts) >= MIN_BAND_SEEDS:  # a band from 2 runs means nothing
            ax.fill_between(taus, lo, hi, color=st["color"], alpha=0.14, lw=0, gid=f"band|{m}")
        entries[_runs_label(data, labels[m], m, sum(t.size for t in ts))] = line
    if taus[0] <= 1.0 <= taus[-1]:
        entries["expert"] = ax.axvline(1.0, color="0.2", ls=":", lw=0.9)
    ax.set_xlim(taus[0], taus[-1])
    ax.set_xlabel(f"final score tau ({data.mode}-normalised; 1 = expert)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Performance profiles, 95% stratified bootstrap band")
    fig.tight_layout()
    _shared_legend(fig, entries, ncol=1)
    return fig


def poi_figure(data: _Data, poi: pd.DataFrame) -> Figure | None:
    """(d) P(X+soar > X) over envs, with stratified bootstrap CI; 0.5 = no difference."""
    agg = poi[poi["env"] == "all"]
    if agg.empty:
        return None
    styles, names = _styles(data), legend_labels(data)
    labels = [_wrap(f"P({names.get(m, m)} > {names.get(b, b)})"
                    + (" (provisional)" if data.provisional("all", m)
                       or data.provisional("all", b) else ""), 34)
              for m, b in zip(agg["method"], agg["baseline"], strict=True)]
    fig = _new_figure(4.8, _rows_height(labels))
    ax = fig.subplots()
    _interval_panel(
        ax, labels, agg["poi"], agg["ci_low"], agg["ci_high"],
        [styles[m]["color"] for m in agg["method"]], [styles[m]["marker"] for m in agg["method"]],
    )  # fmt: skip
    ax.axvline(0.5, color="0.2", ls=":", lw=0.9)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("probability of improvement (final raw return, ties = 1/2)")
    ax.set_title("P(X+soar > X), 95% stratified bootstrap CI")
    fig.tight_layout()
    return fig


def ablation_figures(data: _Data, abl: pd.DataFrame) -> list[tuple[str, Figure]]:
    """(e) final score vs L (critics) and vs sigma (clip, log x), one panel per env.

    One line per value of the other axis, drawn only where it has >= 2 points (a sweep); the
    method without SOAR, when present, is a flat reference line.
    """
    out: list[tuple[str, Figure]] = []
    styles = _styles(data)
    for axis, xlabel, stem in (
        ("critics", "number of critic pairs L", "ablation_critics"),
        ("clip", "clip sigma (log scale)", "ablation_clip"),
    ):
        other, sym = ("clip", "σ") if axis == "critics" else ("critics", "L")
        sub = abl[abl["axis"] == axis].copy()
        sub["_other"] = sub[other].fillna(-1.0)
        sizes = sub.groupby(["env", "base_algo", "_other"])[axis].transform("nunique")
        sub = sub[sizes >= 2]
        if sub.empty:
            continue
        envs = sorted(sub["env"].unique())
        fig, axes, spare = _panels(len(envs))
        entries: dict[str, Any] = {}
        for ax, env in zip(axes, envs, strict=True):
            for base, g in sub[sub["env"] == env].groupby("base_algo", sort=True):
                soar_m = [m for m in data.methods if data.info[m]["base"] == base
                          and data.info[m]["soar"]]  # fmt: skip
                hue = PALETTE[data.bases.index(base) % len(PALETTE)] if base in data.bases \
                    else "0.3"
                for k, (oval, h) in enumerate(g.groupby("_other", sort=True)):
                    h = h.sort_values(axis)
                    lab = f"{base}+soar" + (f" ({sym}={_fmt_num(oval)})" if oval >= 0 else "")
                    color = _darker(_sibling(hue, k)) if soar_m else "0.3"
                    cont = ax.errorbar(
                        h[axis], h["mean"],
                        yerr=[h["mean"] - h["ci_low"], h["ci_high"] - h["mean"]],
                        color=color, ls=SOAR_STYLES[k % len(SOAR_STYLES)],
                        marker=SOAR_MARKERS[k % len(SOAR_MARKERS)], ms=3.5, lw=1.1, capsize=2,
                    )  # fmt: skip
                    entries.setdefault(lab, cont)
                for b in data.methods:
                    if data.info[b]["algo"] == base and not data.info[b]["soar"]:
                        v = data.final_scores(env, b)
                        if v.size:
                            line = ax.axhline(v.mean(), color=styles[b]["color"], lw=1.0)
                            entries.setdefault(f"{b} (no SOAR)", line)
            if axis == "clip":
                ax.set_xscale("log")
            ax.set_title(env)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"final score ({data.norms[env].label})")
        fig.suptitle(f"Ablation over {xlabel.split(' (')[0]}: mean over seeds, 95% t CI")
        fig.tight_layout()
        _shared_legend(fig, entries, spare)
        out.append((stem, fig))
    return out


def tabular_figure(data: _Data, warnings: list[str]) -> Figure | None:
    """(f) tabular value vs MDP trajectories used (log x): det solid, mixture dashed, per L and
    optimism rule, seed mean with a 95% bootstrap band, expert level as a horizontal line."""
    tab = data.df[data.df["env"] == TABULAR_ENV].copy()
    if tab.empty:
        return None
    xcol = "mdp_trajectories"
    if xcol not in tab.columns or tab[xcol].isna().all():
        warnings.append("tabular rows have no mdp_trajectories column; x axis = iteration k")
        xcol = "step"
    tab[xcol] = pd.to_numeric(tab[xcol], errors="coerce")
    tab = tab[tab[xcol] > 0]
    if tab.empty:
        return None
    if "optimism" in tab.columns:
        tab["rule"] = tab["optimism"].where(tab["optimism"].notna(), "none").astype(str)
    else:
        tab["rule"] = "none"
    tab["L"] = tab["critics"].fillna(1)
    rules = sorted(tab["rule"].unique())
    lvals = sorted(tab["L"].unique())
    fig, axes, spare = _panels(len(rules), *((4.2, 3.0) if len(rules) == 1 else (3.0, 2.5)))
    expert = data.scores.get(TABULAR_ENV, (float("nan"), float("nan")))
    has_mix = "mixture_return" in tab.columns
    handles: dict[float, Any] = {}
    counts: dict[float, list[int]] = {}
    extra: dict[str, Any] = {}
    for ax, rule in zip(axes, rules, strict=True):
        for lval, g in tab[tab["rule"] == rule].groupby("L", sort=True):
            color = PALETTE[lvals.index(lval) % len(PALETTE)]
            for col, ls in (("det_return", "-"), ("mixture_return", "--")):
                if col == "mixture_return" and not has_mix:
                    continue
                parts = []
                for _, s in g.groupby("seed"):
                    v = pd.to_numeric(s[col], errors="coerce")
                    per = s[v.notna()].groupby(xcol)[col].mean()
                    if len(per):
                        parts.append((per.index.to_numpy(float), per.to_numpy(float)))
                if not parts:
                    continue
                grid = np.unique(np.concatenate([p[0] for p in parts]))
                mean, lo, hi, _ = bootstrap_band(_interp_rows(parts, grid))
                (line,) = ax.plot(grid, mean, color=color, ls=ls, lw=1.2, gid=f"mean|L={lval}")
                if col == "det_return" and np.isfinite(lo).any():
                    ax.fill_between(grid, lo, hi, where=np.isfinite(lo), color=color, alpha=0.15,
                                    lw=0, gid=f"band|L={lval}")
                if col == "det_return":
                    handles.setdefault(lval, line)
                    counts.setdefault(lval, []).append(len(parts))
        if math.isfinite(expert[0]):
            extra["expert"] = ax.axhline(expert[0], color="black", ls=":", lw=1.0)
        ax.set_xscale("log")
        ax.set_title(f"optimism: {rule}")
        ax.set_xlabel("MDP trajectories used" if xcol != "step" else "iteration k")
        ax.set_ylabel("value (raw, mean over the 2 states)")
    entries = {f"L={_fmt_num(k)} ({_n_label(counts[k])})": h for k, h in sorted(handles.items())}
    if has_mix:
        entries["last iterate"] = matplotlib.lines.Line2D([], [], color="0.3", ls="-")
        entries["mixture of iterates"] = matplotlib.lines.Line2D([], [], color="0.3", ls="--")
    entries.update(extra)
    fig.suptitle("Tabular SOAR-IL (tabular-hard): seed mean, 95% bootstrap CI")
    fig.tight_layout()
    _shared_legend(fig, entries, spare)
    return fig


# ----------------------------------------------------------------------------- all figures


def figure_captions(data: _Data, smooth: int | None, normalized: bool) -> dict[str, str]:
    """report.md captions of the figures whose content depends on the options."""
    k = resolve_smooth(data, smooth)
    how = (f"each seed smoothed by a centred moving average over {k} evaluations (`--smooth {k}`)"
           if k > 1 else "raw evaluations (no smoothing; `--smooth K` averages over K evaluations)")
    faint = "; the raw seed mean is drawn faint behind" if k > 1 else ""
    scale = f"{data.mode}-normalised" if normalized else "raw (`--normalize` draws them normalised)"
    return {
        "learning_curves": (
            f"Deterministic return per env, {scale}: seed mean with a 95% bootstrap interval of "
            f"the mean (seeds resampled), {how}{faint}; methods with fewer than {MIN_BAND_SEEDS} "
            "seeds are drawn seed by seed without a band. n = seeds in the legend ('provisional': "
            "none of them has finished, the mean is over the longest unfinished runs; '+k "
            "partial': k more runs drawn dotted, not in the mean); dotted horizontal lines "
            "are the expert and random scores; grey lines, where present, are the paper's curves "
            "(mean +- std of its seeds, same smoothing)."),
        "average_normalized": (
            f"Mean over envs of the {data.mode}-normalised seed-mean return, each method over the "
            "same envs (methods not run on all of them are left out and named), on a common step "
            "grid up to the shortest env (paper Figure 1 style), with a 95% stratified bootstrap "
            f"band; {how}."),
    }


def draw_figures(
    data: _Data,
    final: pd.DataFrame,
    poi: pd.DataFrame,
    abl: pd.DataFrame,
    fig_dir: Path,
    n_boot: int,
    seed: int,
    warnings: list[str],
    refcurves: dict[tuple[str, str], pd.DataFrame] | None = None,
    smooth: int | None = None,
    normalized: bool = False,
    ref_name: str = "paper",
) -> dict[str, list[Path]]:
    """Draw every figure the results allow into ``fig_dir``; report.md key -> saved paths.
    ``smooth``: evaluations per moving-average window (None: the default for the curves'
    length); ``normalized``: learning curves on the normalised scale."""
    k = resolve_smooth(data, smooth)

    def save(fig: Figure | None, stem: str) -> list[Path]:
        return _save_figure(fig, fig_dir / stem) if fig is not None else []

    figures: dict[str, list[Path]] = {}
    with matplotlib.rc_context(RC):
        figures["learning_curves"] = save(
            learning_curves_figure(data, refcurves, k, normalized, ref_name), "learning_curves")
        figures["average_normalized"] = save(
            average_figure(data, n_boot, seed, k, warnings), "average_normalized")
        figures["final_iqm"] = save(iqm_figure(data, final), "final_iqm")
        figures["performance_profile"] = save(profile_figure(data, n_boot, seed),
                                              "performance_profile")
        figures["probability_of_improvement"] = save(poi_figure(data, poi),
                                                     "probability_of_improvement")
        figures["ablation_critics"], figures["ablation_clip"] = [], []
        for stem, fig in ablation_figures(data, abl):
            figures[stem] = save(fig, stem)
        figures["tabular"] = save(tabular_figure(data, warnings), "tabular")
    return figures
