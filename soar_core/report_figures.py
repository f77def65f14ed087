"""Figures of `soar report`: palette and line styles, axis/legend helpers and one ``_fig_*``
function per figure, each saved as PNG and PDF; ``draw_figures`` draws them all.

Uses matplotlib through ``Figure`` objects on the Agg canvas (no pyplot state), so a report
can be drawn on a machine without a display, torch or gymnasium.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.colors
import matplotlib.lines
import matplotlib.ticker
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from soar_core import stats
from soar_core.reference import LABEL as REFERENCE_LABEL
from soar_core.report_data import (
    _FILE_MODE,
    TABULAR_ENV,
    _curve_matrix,
    _Data,
    _env_average_parts,
    _fmt_num,
    _interp_rows,
    _t_band,
)

FIGURE_BOOT = 1000  # bootstrap replicates for figure bands (tables use n_boot)
# Okabe-Ito, a colour-blind-safe palette (yellow and black last: weakest on white / reserved).
PALETTE = (
    "#0072B2", "#E69F00", "#009E73", "#D55E00", "#56B4E9", "#CC79A7", "#F0E442", "#000000",
)  # fmt: skip
SOAR_STYLES = ("--", "-.", ":", (0, (5, 1, 1, 1)))
PLAIN_STYLES = ("-", (0, (1, 1)), (0, (3, 1, 1, 1, 1, 1)))  # variants of a base method
RC = {
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.labelsize": 8,
    "legend.fontsize": 6.5,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "pdf.fonttype": 42,
}


# ----------------------------------------------------------------------------- saving


def _save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Save ``stem``.png and ``stem``.pdf atomically; returns both paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".{ext}")
        os.close(fd)
        try:
            fig.savefig(tmp, format=ext, dpi=200, bbox_inches="tight")
            os.chmod(tmp, _FILE_MODE)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        paths.append(path)
    return paths


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _fmt_steps(x: float, _pos: Any = None) -> str:
    """Axis ticks as 250k / 1.5M, readable at paper size (no 1e5 offset text)."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:g}k"
    return f"{x:g}"


# ----------------------------------------------------------------------------- styling


def _darker(color: str, factor: float = 0.65) -> tuple[float, float, float]:
    r, g, b = matplotlib.colors.to_rgb(color)
    return (r * factor, g * factor, b * factor)


def _styles(data: _Data) -> dict[str, dict[str, Any]]:
    """Colour per BASE method; X solid, X+soar the same hue darker and dashed; further variants
    of one of them (another critic reward, another L...) get the next line style."""
    out = {}
    soar_seen: dict[str, int] = {}
    plain_seen: dict[str, int] = {}
    for m in data.methods:
        base = data.info[m]["base"]
        color = PALETTE[data.bases.index(base) % len(PALETTE)]
        if data.info[m]["soar"]:
            k = soar_seen.get(base, 0)
            soar_seen[base] = k + 1
            out[m] = {
                "color": _darker(color),
                "linestyle": SOAR_STYLES[k % len(SOAR_STYLES)],
                "marker": "s",
            }
        else:  # variants of one base method (e.g. env- and learned-reward critics) differ too
            k = plain_seen.get(base, 0)
            plain_seen[base] = k + 1
            out[m] = {"color": color, "linestyle": PLAIN_STYLES[k % len(PLAIN_STYLES)],
                      "marker": "o"}
    return out


def _grid_shape(n: int, max_cols: int = 3) -> tuple[int, int]:
    cols = min(max_cols, n)
    return math.ceil(n / cols), cols


# ----------------------------------------------------------------------------- figures


def _n_label(counts: Sequence[int]) -> str:
    lo, hi = min(counts), max(counts)
    return f"n={lo}" if lo == hi else f"n={lo}–{hi}"


def _shared_legend(fig: Figure, entries: dict[str, Any], title: str | None = None) -> None:
    """One legend right of all panels: colours are the same in every panel, and a legend
    inside small panels hides the curves."""
    if entries:
        fig.legend(list(entries.values()), list(entries.keys()), loc="center left",
                   bbox_to_anchor=(1.0, 0.5), frameon=False, title=title)  # fmt: skip


def _steps_axis(ax: Any) -> None:
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_fmt_steps))


def _fig_learning_curves(data: _Data, out: Path,
                         refcurves: dict[tuple[str, str], pd.DataFrame] | None = None
                         ) -> list[Path]:
    """(a) one panel per env: raw seed-mean return with a 95% t band, n seeds in the legend;
    with `refcurves`, the matching reference curve (mean +- std) beside each, in thin grey."""
    envs = data.envs(tabular=False)
    if not envs:
        return []
    styles = _styles(data)
    rows, cols = _grid_shape(len(envs))
    fig = _new_figure(2.5 * cols, 2.1 * rows + 0.3)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[len(envs) :]:
        ax.set_visible(False)
    handles: dict[str, Any] = {}
    counts: dict[str, list[int]] = {}
    ref: dict[str, Any] = {}
    for ax, env in zip(axes.ravel(), envs, strict=False):
        for m in data.methods_in(env):
            runs = data.group(env, m)
            grid, mat = _curve_matrix(runs, common=False, value="raw")
            if not grid.size:
                continue
            mean, lo, hi, _ = _t_band(mat)
            st = styles[m]
            (line,) = ax.plot(grid, mean, color=st["color"], ls=st["linestyle"], lw=1.3)
            ax.fill_between(grid, lo, hi, color=st["color"], alpha=0.15, lw=0)
            handles.setdefault(m, line)
            counts.setdefault(m, []).append(len(runs))
            rc = (refcurves or {}).get((env, m))
            if rc is not None and len(rc):  # over our steps (and a little more), not beyond
                rc = rc[rc["step"] <= 1.15 * float(data.df.loc[data.df["env"] == env, "step"].max())]
                (rline,) = ax.plot(rc["step"], rc["mean"], color="0.45", lw=0.8, ls=st["linestyle"])
                sd = rc["std"].fillna(0.0)
                ax.fill_between(rc["step"], rc["mean"] - sd, rc["mean"] + sd, color="0.5",
                                alpha=0.10, lw=0)
                ref.setdefault(REFERENCE_LABEL, rline)
        if env in data.scores:
            e, r = data.scores[env]
            ref["expert"] = ax.axhline(e, color="0.35", ls=":", lw=0.9)
            if math.isfinite(r):
                ref["random"] = ax.axhline(r, color="0.65", ls=":", lw=0.9)
        ax.set_title(env)
        ax.set_xlabel("policy-phase env steps")
        ax.set_ylabel("return (raw)")
        _steps_axis(ax)
    entries = {f"{m} ({_n_label(counts[m])})": handles[m] for m in data.methods if m in handles}
    entries.update(ref)
    fig.suptitle("Learning curves: seed mean, 95% t band over seeds (raw deterministic return)")
    fig.tight_layout()
    _shared_legend(fig, entries, title="method (seeds)")
    return _save_figure(fig, out / "learning_curves")


def _fig_average(data: _Data, out: Path, n_boot: int, seed: int) -> list[Path]:
    """(b) across-env average of normalised return vs step (paper Figure 1 style)."""
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    if not scored:
        return []
    styles = _styles(data)
    fig = _new_figure(3.6, 2.6)
    ax = fig.subplots()
    rng = np.random.default_rng(seed)
    entries: dict[str, Any] = {}
    for m in data.methods:
        envs = [e for e in scored if m in data.methods_in(e)]
        parts = _env_average_parts(data, m, envs)
        if parts is None:
            continue
        grid, mats, used = parts
        mean = np.mean([mt.mean(axis=0) for mt in mats], axis=0)
        boot = np.mean(
            [stats.bootstrap_mean_curves(mt, min(n_boot, FIGURE_BOOT), rng) for mt in mats], axis=0
        )
        lo, hi = np.quantile(boot, [0.025, 0.975], axis=0)
        st = styles[m]
        n = sum(mt.shape[0] for mt in mats)
        (line,) = ax.plot(grid, mean, color=st["color"], ls=st["linestyle"], lw=1.4)
        ax.fill_between(grid, lo, hi, color=st["color"], alpha=0.15, lw=0)
        entries[f"{m} ({len(used)} env, {n} runs)"] = line
    if not entries:
        return []
    entries["expert"] = ax.axhline(1.0, color="0.35", ls=":", lw=0.9)
    ax.set_xlabel("policy-phase env steps")
    ax.set_ylabel(f"mean normalised return ({data.mode})")
    ax.set_title("Average over envs with scores\n(common grid up to the shortest env; 95% band)")
    _steps_axis(ax)
    fig.tight_layout()
    _shared_legend(fig, entries)
    return _save_figure(fig, out / "average_normalized")


def _interval_panel(ax: Any, labels: list[str], pts, lows, highs, colors, markers) -> None:
    y = np.arange(len(labels))[::-1]
    for yi, p, lo, hi, c, mk in zip(y, pts, lows, highs, colors, markers, strict=True):
        ax.plot([lo, hi], [yi, yi], color=c, lw=3.5, alpha=0.55, solid_capstyle="butt")
        ax.plot([p], [yi], marker=mk, color=c, ms=4.5, mec="white", mew=0.5, ls="none")
    ax.set_yticks(y)
    ax.set_yticklabels(labels)
    ax.set_ylim(-0.7, len(labels) - 0.3)
    ax.grid(axis="x", color="0.9", lw=0.6)


def _fig_iqm(data: _Data, final: pd.DataFrame, out: Path) -> list[Path]:
    """(c) IQM and mean of final normalised scores over envs with stratified-bootstrap CIs."""
    agg = final[final["env"] == "all"]
    if agg.empty:
        return []
    styles = _styles(data)
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    methods = [m for m in data.methods if m in set(agg["method"])]
    agg = agg.set_index("method").loc[methods]
    n_env = {m: sum(m in data.methods_in(e) for e in scored) for m in methods}
    labels = [f"{m} ({n_env[m]} env)" for m in methods]
    fig = _new_figure(5.2, 0.8 + 0.28 * len(methods))
    ax = fig.subplots()
    _interval_panel(
        ax, labels, agg["iqm"], agg["ci_low"], agg["ci_high"],
        [styles[m]["color"] for m in methods], [styles[m]["marker"] for m in methods],
    )  # fmt: skip
    ax.axvline(1.0, color="0.35", ls=":", lw=0.9)
    ax.set_xlabel(f"IQM of final score ({data.mode}-normalised; 1 = expert)")
    ax.set_title("Final-score IQM, 95% stratified bootstrap CI")
    fig.tight_layout()
    return _save_figure(fig, out / "final_iqm")


def _fig_profiles(data: _Data, out: Path, n_boot: int, seed: int) -> list[Path]:
    """(c') performance profiles: fraction of runs above each normalised final score."""
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    per = {m: [data.final_scores(e, m) for e in scored if m in data.methods_in(e)]
           for m in data.methods}
    per = {m: [t for t in ts if t.size] for m, ts in per.items()}
    per = {m: ts for m, ts in per.items() if ts}
    if not per:
        return []
    top = max(1.2, max(float(np.max(np.concatenate(ts))) for ts in per.values()) * 1.05)
    taus = np.linspace(0.0, top, 81)
    styles = _styles(data)
    fig = _new_figure(4.8, 3.2)
    ax = fig.subplots()
    for m, ts in per.items():
        frac, lo, hi = stats.performance_profile(ts, taus, n_boot=n_boot, seed=seed)
        st = styles[m]
        ax.plot(taus, frac, color=st["color"], ls=st["linestyle"], lw=1.3,
                label=f"{m} ({sum(t.size for t in ts)} runs)")
        ax.fill_between(taus, lo, hi, color=st["color"], alpha=0.15, lw=0)
    ax.axvline(1.0, color="0.35", ls=":", lw=0.9)
    ax.set_xlabel(f"final score tau ({data.mode}-normalised; 1 = expert)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7)
    ax.set_title("Performance profiles, 95% stratified bootstrap band")
    fig.tight_layout()
    return _save_figure(fig, out / "performance_profile")


def _fig_poi(data: _Data, poi: pd.DataFrame, out: Path) -> list[Path]:
    """(d) P(X+soar > X) over envs, with stratified bootstrap CI; 0.5 = no difference."""
    agg = poi[poi["env"] == "all"]
    if agg.empty:
        return []
    styles = _styles(data)
    labels = [f"P({m} > {b})" for m, b in zip(agg["method"], agg["baseline"], strict=True)]
    fig = _new_figure(4.6, 0.8 + 0.3 * len(agg))
    ax = fig.subplots()
    _interval_panel(
        ax, labels, agg["poi"], agg["ci_low"], agg["ci_high"],
        [styles[m]["color"] for m in agg["method"]], ["s"] * len(agg),
    )  # fmt: skip
    ax.axvline(0.5, color="0.35", ls=":", lw=0.9)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("probability of improvement (final raw return, ties = 1/2; rank-based)")
    ax.set_title("Probability of improvement of X+soar over X, 95% CI")
    fig.tight_layout()
    return _save_figure(fig, out / "probability_of_improvement")


def _fig_ablation(data: _Data, abl: pd.DataFrame, out: Path) -> list[Path]:
    """(e) final score vs L (critics) and vs sigma (clip, log x), one panel per env.

    One line per value of the other axis, drawn only where it has >= 2 points (a sweep); the
    method without SOAR, when present, is a flat reference line.
    """
    paths: list[Path] = []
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
        rows, cols = _grid_shape(len(envs))
        fig = _new_figure(2.5 * cols, 2.1 * rows + 0.3)
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax in axes.ravel()[len(envs) :]:
            ax.set_visible(False)
        entries: dict[str, Any] = {}
        for ax, env in zip(axes.ravel(), envs, strict=False):
            for base, g in sub[sub["env"] == env].groupby("base_algo", sort=True):
                soar_m = [m for m in data.methods if data.info[m]["base"] == base
                          and data.info[m]["soar"]]  # fmt: skip
                color = styles[soar_m[0]]["color"] if soar_m else "0.3"
                for k, (oval, h) in enumerate(g.groupby("_other", sort=True)):
                    h = h.sort_values(axis)
                    lab = f"{base}+soar" + (f" ({sym}={_fmt_num(oval)})" if oval >= 0 else "")
                    cont = ax.errorbar(
                        h[axis], h["mean"],
                        yerr=[h["mean"] - h["ci_low"], h["ci_high"] - h["mean"]],
                        color=color, ls=SOAR_STYLES[k % len(SOAR_STYLES)],
                        marker="sDo^v"[k % 5], ms=3.5, lw=1.1, capsize=2,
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
        _shared_legend(fig, entries)
        paths += _save_figure(fig, out / stem)
    return paths


def _fig_tabular(data: _Data, out: Path, warnings: list[str]) -> list[Path]:
    """(f) tabular value vs MDP trajectories used (log x): det solid, mixture dashed, per L and
    optimism rule, seed mean with 95% t band, expert level as a horizontal line."""
    tab = data.df[data.df["env"] == TABULAR_ENV].copy()
    if tab.empty:
        return []
    xcol = "mdp_trajectories"
    if xcol not in tab.columns or tab[xcol].isna().all():
        warnings.append("tabular rows have no mdp_trajectories column; x axis = iteration k")
        xcol = "step"
    tab[xcol] = pd.to_numeric(tab[xcol], errors="coerce")
    tab = tab[tab[xcol] > 0]
    if tab.empty:
        return []
    if "optimism" in tab.columns:
        tab["rule"] = tab["optimism"].where(tab["optimism"].notna(), "none").astype(str)
    else:
        tab["rule"] = "none"
    tab["L"] = tab["critics"].fillna(1)
    rules = sorted(tab["rule"].unique())
    lvals = sorted(tab["L"].unique())
    fig = _new_figure(2.8 * len(rules), 2.4)
    axes = fig.subplots(1, len(rules), squeeze=False)[0]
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
                mean, lo, hi, _ = _t_band(_interp_rows(parts, grid))
                (line,) = ax.plot(grid, mean, color=color, ls=ls, lw=1.2)
                if col == "det_return":
                    ax.fill_between(grid, lo, hi, color=color, alpha=0.15, lw=0)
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
    fig.suptitle("Tabular SOAR-IL (tabular-hard): seed mean, 95% t band")
    fig.tight_layout()
    _shared_legend(fig, entries)
    return _save_figure(fig, out / "tabular")



# ----------------------------------------------------------------------------- all figures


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
) -> dict[str, list[Path]]:
    """Draw every figure the results allow into ``fig_dir``; report.md key -> saved paths."""
    figures: dict[str, list[Path]] = {}
    with matplotlib.rc_context(RC):
        figures["learning_curves"] = _fig_learning_curves(data, fig_dir, refcurves)
        figures["average_normalized"] = _fig_average(data, fig_dir, n_boot, seed)
        figures["final_iqm"] = _fig_iqm(data, final, fig_dir)
        figures["performance_profile"] = _fig_profiles(data, fig_dir, n_boot, seed)
        figures["probability_of_improvement"] = _fig_poi(data, poi, fig_dir)
        abl_paths = _fig_ablation(data, abl, fig_dir)
        figures["ablation_critics"] = [p for p in abl_paths if "critics" in p.name]
        figures["ablation_clip"] = [p for p in abl_paths if "clip" in p.name]
        figures["tabular"] = _fig_tabular(data, fig_dir, warnings)
    return figures
