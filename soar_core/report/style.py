"""The look of every figure of `soar report`: palette and line styles (one Okabe-Ito hue per
base method, X+soar darker and dashed, variants a sibling hue), matplotlib settings, panel
layout and shared legends, and saving a figure as PNG and PDF atomically. The reasons for
each choice are in the docstring of soar_core.report.figures."""

from __future__ import annotations

import colorsys
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.colors
import matplotlib.lines
import matplotlib.ticker
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from soar_core.files import atomic_path
from soar_core.report.data import _Data, _fmt_num
from soar_core.report.load import CONFIG_AXES, fmt_steps

FIGURE_BOOT = 1000  # bootstrap replicates for figure bands (tables use n_boot)
MIN_BAND_SEEDS = 3  # below this a band means little: seeds are drawn one by one instead
# Okabe-Ito, a colour-blind-safe palette (yellow and black last: weakest on white / reserved).
PALETTE = (
    "#0072B2", "#E69F00", "#009E73", "#D55E00", "#56B4E9", "#CC79A7", "#F0E442", "#000000",
)  # fmt: skip
# no dotted pattern: dotted lines are partial runs, the expert and the random policy
PLAIN_STYLES = ("-", (0, (10, 1.5)), (0, (4, 1.5, 1, 1.5, 1, 1.5)), (0, (6, 2)))
SOAR_STYLES = ("--", "-.", (0, (1, 1.5, 4, 1.5)), (0, (8, 2, 2, 2)))
PLAIN_MARKERS = ("o", "^", "v", "P")
SOAR_MARKERS = ("s", "D", "X", "*")
PAPER_GREYS = ("0.55", "0.25", "0.7", "0.4")
SOAR_DARKEN = 0.62  # X+soar: X's colour times this
VARIANT_HUE_SHIFT = (0.0, -0.07, 0.07, -0.12)  # hue turns: variant k of a method, a sibling hue
SMOOTH_FRACTION = 20  # default window: about 1/20 of the longest curve's evaluations, odd
RC = {
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "0.92",
    "grid.linewidth": 0.6,
    "pdf.fonttype": 42,
}


# ----------------------------------------------------------------------------- saving


def _save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Save ``stem``.png and ``stem``.pdf atomically; returns both paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        with atomic_path(path, suffix=f".{ext}") as tmp:
            fig.savefig(tmp, format=ext, dpi=200, bbox_inches="tight")
        paths.append(path)
    return paths


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _fmt_steps(x: float, _pos: Any = None) -> str:
    """Axis ticks as 250k / 1.5M, readable at paper size (no 1e5 offset text)."""
    return fmt_steps(x)


# ----------------------------------------------------------------------------- styling


def _darker(color: Any, factor: float = SOAR_DARKEN) -> tuple[float, float, float]:
    r, g, b = matplotlib.colors.to_rgb(color)
    return (r * factor, g * factor, b * factor)


def _sibling(color: str, k: int) -> tuple[float, float, float]:
    """Variant k of a method: its hue turned a little (and lightened), so variants of one base
    stay recognisably that base yet differ in colour, not only in dashes."""
    if k == 0:
        return matplotlib.colors.to_rgb(color)
    h, lig, s = colorsys.rgb_to_hls(*matplotlib.colors.to_rgb(color))
    shift = VARIANT_HUE_SHIFT[k % len(VARIANT_HUE_SHIFT)] or 0.1 * k
    lig = min(0.6, lig + 0.04 * ((k + 1) // 2))
    return colorsys.hls_to_rgb((h + shift) % 1.0, lig, s)


def _styles(data: _Data) -> dict[str, dict[str, Any]]:
    """Per method: colour (hue per base; X+soar darker), line style and marker.

    The k-th variant of X (methods of one base and soar flag, in ``data.methods`` order: those
    that keep the paper's way first) gets a sibling hue, the k-th marker and the k-th dash; an
    X+soar variant takes the colour of the X it pairs with (``data.pairs``), darker, so ``X
    [env]`` and ``X+soar [env]`` read as a pair even where X has more variants (remedies).
    """
    out = {}
    seen: dict[tuple[str, bool], int] = {}
    hue_of: dict[str, int] = {}
    partner = dict(data.pairs())  # X+soar -> its X (plain methods come first in data.methods)
    for m in data.methods:
        base, soar = data.info[m]["base"], bool(data.info[m]["soar"])
        k = seen.get((base, soar), 0)
        seen[(base, soar)] = k + 1
        hue_of[m] = hue_of.get(partner.get(m, ""), k)
        color = _sibling(PALETTE[data.bases.index(base) % len(PALETTE)], hue_of[m])
        if soar:
            out[m] = {"color": _darker(color), "linestyle": SOAR_STYLES[k % len(SOAR_STYLES)],
                      "marker": SOAR_MARKERS[k % len(SOAR_MARKERS)], "variant": k}
        else:
            out[m] = {"color": color, "linestyle": PLAIN_STYLES[k % len(PLAIN_STYLES)],
                      "marker": PLAIN_MARKERS[k % len(PLAIN_MARKERS)], "variant": k}
    return out


def legend_labels(data: _Data) -> dict[str, str]:
    """Method label for legends, naming every config field in which variants of one algorithm
    differ: a label that leaves a field at its default (soar's learned-reward critics carry no
    tag) gets it, so two variants never read as one method."""
    df = data.df
    out = {m: m for m in data.methods}
    for _algo, g in df.groupby("algo", sort=False):
        methods = [m for m in dict.fromkeys(g["method"]) if m in out]
        if len(methods) < 2:
            continue
        for col, sym in CONFIG_AXES:
            if col not in g.columns:
                continue
            vals = {m: set(g.loc[g["method"] == m, col].dropna().astype(str)) for m in methods}
            if len(set().union(*vals.values())) < 2:
                continue
            for m in methods:
                if len(vals[m]) != 1:
                    continue
                (v,) = vals[m]
                if col == "critic_reward":
                    if "critics]" not in out[m] and "critic reward" not in out[m]:
                        out[m] += f" [{v}-reward critics]"
                elif f"{sym}=" not in out[m]:
                    try:
                        v = _fmt_num(float(v))
                    except ValueError:
                        pass
                    out[m] += f" ({sym}={v})"
    return out


def _wrap(label: str, width: int = 30) -> str:
    """Long labels on several lines (break at spaces, never inside a method name)."""
    return "\n".join(textwrap.wrap(label, width, break_long_words=False,
                                   break_on_hyphens=False)) or label


def _n_label(counts: Sequence[int]) -> str:
    lo, hi = min(counts), max(counts)
    return f"n={lo}" if lo == hi else f"n={lo}–{hi}"


# ----------------------------------------------------------------------------- layout


def grid_shape(n: int) -> tuple[int, int]:
    """(rows, cols) for n panels: as square as reads well, at most 4 columns; 4 envs are 2x2."""
    cols = {1: 1, 2: 2, 3: 3, 4: 2, 5: 3, 6: 3, 7: 4, 8: 4, 9: 3}.get(n, 4)
    return math.ceil(n / cols), cols


def _panels(n: int, panel_w: float = 3.2, panel_h: float = 2.5
            ) -> tuple[Figure, list[Any], list[Any]]:
    """A figure with exactly n axes on a grid (no empty panels); the spare grid cells are
    returned so the shared legend can sit in them."""
    rows, cols = grid_shape(n)
    fig = _new_figure(panel_w * cols, panel_h * rows)
    gs = fig.add_gridspec(rows, cols)
    cells = [gs[i // cols, i % cols] for i in range(rows * cols)]
    axes = [fig.add_subplot(c) for c in cells[:n]]
    return fig, axes, cells[n:]


def _shared_legend(fig: Figure, entries: dict[str, Any], spare: Sequence[Any] = (),
                   title: str | None = None, ncol: int | None = None) -> None:
    """One legend for all panels (colours are the same in every panel): in the grid's spare
    cells when there are any, else centred below the panels. Call after tight_layout."""
    if not entries:
        return
    if spare:
        box = spare[0].get_position(fig)
        right = spare[-1].get_position(fig)
        fig.legend(list(entries.values()), list(entries.keys()), loc="center",
                   bbox_to_anchor=(box.x0, box.y0, right.x1 - box.x0, box.height),
                   frameon=False, title=title, ncol=1)
        return
    width = fig.get_figwidth()
    longest = max(len(k) for k in entries)
    ncol = ncol or max(1, min(len(entries), int(width / max(1.2, 0.045 * longest + 0.6))))
    fig.legend(list(entries.values()), list(entries.keys()), loc="upper center",
               bbox_to_anchor=(0.5, 0.0), frameon=False, title=title, ncol=ncol)


def _steps_axis(ax: Any) -> None:
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_fmt_steps))
