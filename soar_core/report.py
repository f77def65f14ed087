"""`soar report`: tables, figures and report.md from learning curves.

Needs only numpy, pandas, matplotlib (Agg, through ``Figure`` objects, so no pyplot state),
json and rich: a report can be made on a machine without torch or gymnasium.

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
  interpolation (no extrapolation); learning-curve bands are 95% Student-t intervals of the seed
  mean; aggregate intervals are stratified bootstrap percentile intervals (soar_core.stats).
* Sample efficiency: target = the baseline's final normalised return (last point of its
  seed-mean curve, or of the across-env average for ``all``); steps = first crossing with linear
  interpolation between evaluations. The ``--threshold`` variant (target = threshold on the
  normalised scale: threshold x expert for ``expert``) is written to
  ``tables/steps_to_threshold.csv`` with the same columns.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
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

REQUIRED_COLUMNS = ("env", "algo", "seed", "step", "det_return")
TABULAR_ENV = "tabular-hard"
NORMALIZATIONS = ("d4rl", "expert")
FINAL_FRACTION = 0.1
COMPLETE_FRACTION = 0.95
FIGURE_BOOT = 1000  # bootstrap replicates for figure bands (tables use n_boot)

FINAL_COLUMNS = ["env", "method", "normalization", "n_seeds", "mean", "iqm", "ci_low", "ci_high"]
SE_COLUMNS = [
    "env", "method", "baseline", "target", "steps_baseline", "steps_method", "ratio",
    "ci_low", "ci_high",
]  # fmt: skip
POI_COLUMNS = ["env", "method", "baseline", "n_method", "n_baseline", "poi", "ci_low", "ci_high"]
ABLATION_COLUMNS = [
    "env", "base_algo", "axis", "critics", "clip", "normalization", "n_seeds", "mean",
    "ci_low", "ci_high",
]  # fmt: skip

# Base methods in a fixed order so colours follow the paper's list; unknown names go last.
KNOWN_BASES = (
    "ml-irl", "ml-irl-sa", "rkl", "csil", "gail", "sqil", "opt-ail", "opt-ail-sa", "bc", "tabular",
)  # fmt: skip
# Okabe-Ito, a colour-blind-safe palette (yellow and black last: weakest on white / reserved).
PALETTE = (
    "#0072B2", "#E69F00", "#009E73", "#D55E00", "#56B4E9", "#CC79A7", "#F0E442", "#000000",
)  # fmt: skip
SOAR_STYLES = ("--", "-.", ":", (0, (5, 1, 1, 1)))
# Columns that tell runs of one algo apart (grid axes of a sweep) and their short labels.
# Numeric ones are coerced to numbers; "experts" is the number of expert trajectories.
CONFIG_AXES = (("critics", "L"), ("clip", "σ"), ("optimism", "opt"), ("experts", "experts"))
NUMERIC_AXES = ("critics", "clip", "experts")
PAIR_AXES = ("optimism", "experts")  # axes an X+soar / X pair must agree on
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


# ----------------------------------------------------------------------------- atomic io


def _umask_mode() -> int:
    """0o666 minus the process umask: mkstemp's 0o600 would hide reports from collaborators."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _umask_mode()


def _atomic_write_text(path: Path, text: str) -> None:
    """Write via a temp file in the same directory and os.replace, so readers never see a
    half-written file (e.g. a report regenerated while a sweep is running)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _atomic_write_csv(df: pd.DataFrame, path: Path) -> None:
    _atomic_write_text(path, df.to_csv(index=False, lineterminator="\n"))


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


# ----------------------------------------------------------------------------- loading


def _read_table(path: Path) -> tuple[pd.DataFrame | None, str | None]:
    """Read one parquet/CSV file; (None, reason) when it cannot be used."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            df = pd.read_parquet(path)
        elif suffix == ".csv":
            df = pd.read_csv(path)
        else:
            return None, f"{path}: not a .parquet or .csv file, skipped"
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported, not fatal
        return None, f"{path}: unreadable ({type(exc).__name__}: {exc}), skipped"
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        return None, f"{path}: missing required column(s) {', '.join(missing)}, skipped"
    df = df.copy()
    df["source"] = str(path)
    return df, None


def _run_meta(curve: Path) -> tuple[str | None, float | None]:
    """(state from status.json, policy-phase step budget from config.json) of a run folder."""
    status = curve.parent / "status.json"
    state = _status_of(status) if status.exists() else None
    if state in ("unknown", "unreadable status.json"):
        state = None
    budget = None
    cfg = curve.parent / "config.json"
    if cfg.exists():
        try:
            steps = json.loads(cfg.read_text()).get("steps")
            budget = float(steps) if steps is not None else None
        except Exception:  # noqa: BLE001 - the budget is optional information
            budget = None
    return state, budget


def _status_of(status_file: Path) -> str:
    try:
        obj = json.loads(status_file.read_text())
    except Exception:  # noqa: BLE001
        return "unreadable status.json"
    if isinstance(obj, dict):
        for key in ("status", "state"):
            if key in obj:
                return str(obj[key])
    return "unknown"


def _to_bool(values: pd.Series) -> pd.Series:
    def conv(v: Any) -> Any:
        if isinstance(v, bool | np.bool_):
            return bool(v)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return None
        s = str(v).strip().lower()
        if s in ("true", "1", "yes", "1.0"):
            return True
        if s in ("false", "0", "no", "0.0"):
            return False
        return None

    return values.map(conv)


def load_results(inputs: Sequence[Path]) -> tuple[pd.DataFrame, list[str]]:
    """Read result dirs (``**/curve.parquet``) and/or parquet/CSV tables into one frame.

    Returns the cleaned long-format frame and human-readable warnings (unreadable files, runs
    with a status.json but no curve yet, dropped rows, duplicates). Never raises for bad data.
    """
    warnings: list[str] = []
    frames: list[pd.DataFrame] = []
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            files = sorted(p.glob("**/curve.parquet"))
            for st in sorted(p.glob("**/status.json")):
                if not (st.parent / "curve.parquet").exists():
                    warnings.append(
                        f"run {st.parent.name}: no curve.parquet yet (status: {_status_of(st)})"
                    )
            if not files:
                warnings.append(f"{p}: no curve.parquet files found")
        elif p.is_file():
            files = [p]
        else:
            warnings.append(f"{p}: no such file or directory")
            continue
        for f in files:
            df, why = _read_table(f)
            if why:
                warnings.append(why)
            elif df is not None and len(df):
                if f.name == "curve.parquet":
                    df["run_state"], df["run_budget"] = _run_meta(f)
                frames.append(df)
    if not frames:
        return pd.DataFrame(columns=list(REQUIRED_COLUMNS)), warnings
    # all-NaN optional columns would make concat guess dtypes; required ones must stay
    frames = [
        f.drop(columns=[c for c in f.columns if c not in REQUIRED_COLUMNS and f[c].isna().all()])
        for f in frames
    ]
    df = pd.concat(frames, ignore_index=True, sort=False)
    return _clean(df, warnings), warnings


def _clean(df: pd.DataFrame, warnings: list[str]) -> pd.DataFrame:
    """Coerce types, derive base_algo / soar, drop unusable rows and duplicates."""
    df["env"] = df["env"].astype("string").str.strip()
    df["algo"] = df["algo"].astype("string").str.strip()
    for col in ("seed", "step"):
        df[col] = pd.to_numeric(df[col], errors="coerce")
    df["det_return"] = pd.to_numeric(df["det_return"], errors="coerce").astype(float)
    bad = df["env"].isna() | df["algo"].isna() | df["seed"].isna() | df["step"].isna()
    if bad.any():
        warnings.append(f"{int(bad.sum())} row(s) without env/algo/seed/step dropped")
        df = df[~bad].copy()
    df["seed"] = df["seed"].astype("int64")
    df["step"] = df["step"].astype("int64")
    df["env"] = df["env"].astype(str)
    df["algo"] = df["algo"].astype(str)
    derived = df["algo"].str.replace(r"\+soar$", "", regex=True)
    if "base_algo" in df.columns:
        base = df["base_algo"].astype("string")
        df["base_algo"] = base.where(base.notna() & (base.str.len() > 0), derived).astype(str)
    else:
        df["base_algo"] = derived
    soar_from_name = df["algo"].str.endswith("+soar")
    if "soar" in df.columns:
        conv = _to_bool(df["soar"])
        df["soar"] = conv.where(conv.notna(), soar_from_name).astype(bool)
    else:
        df["soar"] = soar_from_name.astype(bool)
    for col in ("critics", "clip"):
        if col not in df.columns:
            df[col] = np.nan
    for col, _ in CONFIG_AXES:
        if col in NUMERIC_AXES and col in df.columns:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
        elif col in df.columns:
            df[col] = df[col].astype("string").str.strip().astype(object)
    axes = [c for c, _ in CONFIG_AXES if c in df.columns]
    key = ["env", "algo", *axes, "seed", "step"]
    dup = df.duplicated(subset=key, keep="last")
    if dup.any():
        warnings.append(
            f"{int(dup.sum())} duplicate evaluation row(s) (same env/algo/config/seed/step) "
            "dropped, keeping the last one read"
        )
        df = df[~dup]
    if "run_id" in df.columns:
        ids = df.groupby(["env", "algo", *axes, "seed"], dropna=False)["run_id"].nunique()
        clash = ids[ids > 1]
        if len(clash):
            warnings.append(
                f"{len(clash)} run(s) (same env/algo/config/seed) come with several run_ids, "
                "e.g. different budgets or hyperparameters; their curves were merged"
            )
    return df.sort_values(["env", "algo", "seed", "step"], kind="stable").reset_index(drop=True)


def _resolve_scores(
    envs: Iterable[str],
    expert_dir: Path = Path("expert_data"),
    scores_file: Path | None = None,
    frame: pd.DataFrame | None = None,
) -> tuple[dict[str, tuple[float, float]], dict[str, str], list[str]]:
    """Scores, where each came from, and warnings. Priority: --scores file, meta.json, rows."""
    envs = sorted(set(envs))
    scores: dict[str, tuple[float, float]] = {}
    sources: dict[str, str] = {}
    warnings: list[str] = []
    if scores_file is not None:
        sf = Path(scores_file)
        if not sf.is_file():
            raise ValueError(f"--scores file {sf} does not exist")
        table, why = None, None
        try:
            table = pd.read_parquet(sf) if sf.suffix.lower() == ".parquet" else pd.read_csv(sf)
        except Exception as exc:  # noqa: BLE001
            why = f"{type(exc).__name__}: {exc}"
        if table is None:
            raise ValueError(f"--scores file {sf} is unreadable ({why})")
        need = [c for c in ("env", "expert_return", "random_return") if c not in table.columns]
        if need:
            raise ValueError(f"--scores file {sf} lacks column(s) {', '.join(need)}")
        for _, row in table.iterrows():
            env = str(row["env"]).strip()
            e = pd.to_numeric(row["expert_return"], errors="coerce")
            r = pd.to_numeric(row["random_return"], errors="coerce")
            if env in envs and pd.notna(e):
                scores[env] = (float(e), float(r) if pd.notna(r) else float("nan"))
                sources[env] = f"--scores {sf.name}"
    for env in envs:
        if env in scores:
            continue
        meta = Path(expert_dir) / env / "meta.json"
        if meta.is_file():
            try:
                obj = json.loads(meta.read_text())
                e = float(obj["expert_return"])
                r = float(obj.get("random_return", float("nan")))
                if math.isfinite(e):
                    scores[env] = (e, r)
                    sources[env] = str(meta)
            except Exception as exc:  # noqa: BLE001
                warnings.append(f"{meta}: unusable ({type(exc).__name__}: {exc})")
    if frame is not None and len(frame) and "expert_return" in frame.columns:
        for env in envs:
            if env in scores:
                continue
            rows = frame[frame["env"] == env]
            e = pd.to_numeric(rows["expert_return"], errors="coerce").dropna()
            if "random_return" in rows.columns:
                r = pd.to_numeric(rows["random_return"], errors="coerce").dropna()
            else:
                r = pd.Series(dtype=float)
            if len(e):
                scores[env] = (float(e.median()), float(r.median()) if len(r) else float("nan"))
                sources[env] = "result rows"
    return scores, sources, warnings


def load_scores(
    envs: Iterable[str],
    expert_dir: Path = Path("expert_data"),
    scores_file: Path | None = None,
    frame: pd.DataFrame | None = None,
) -> dict[str, tuple[float, float]]:
    """env -> (expert_return, random_return); ``scores_file`` overrides ``EXPERT_DIR/<env>/
    meta.json``, which overrides expert/random columns carried by the result rows. Envs with no
    score are absent; random_return may be NaN (then only ``expert`` normalisation applies)."""
    return _resolve_scores(envs, expert_dir, scores_file, frame)[0]


# ----------------------------------------------------------------------------- preparation


@dataclass(frozen=True)
class _Norm:
    """score = (R - offset) / scale; label is the normalisation actually used for the env."""

    offset: float
    scale: float
    label: str

    def __call__(self, x: Any) -> Any:
        return (np.asarray(x, dtype=float) - self.offset) / self.scale

    @property
    def scored(self) -> bool:
        return self.label != "raw"


def _make_norms(
    envs: Iterable[str], scores: dict[str, tuple[float, float]], mode: str, warnings: list[str]
) -> dict[str, _Norm]:
    norms = {}
    for env in sorted(set(envs)):
        raw = _Norm(0.0, 1.0, "raw")
        if env not in scores:
            norms[env] = raw
            continue
        e, r = scores[env]
        if mode == "d4rl":
            if not math.isfinite(r) or e == r:
                warnings.append(f"{env}: no usable random_return for d4rl normalisation; raw")
                norms[env] = raw
                continue
            if e < r:
                warnings.append(f"{env}: expert return {e:g} is below random {r:g}")
            norms[env] = _Norm(r, e - r, mode)
        else:
            if e == 0:
                warnings.append(f"{env}: expert return is 0, cannot normalise by it; raw")
                norms[env] = raw
                continue
            if e < 0:
                warnings.append(f"{env}: expert return {e:g} is negative; R/expert flips order")
            norms[env] = _Norm(0.0, e, mode)
    return norms


def _fmt_num(x: float) -> str:
    return f"{x:g}"


def _fmt_val(x: Any) -> str:
    return _fmt_num(float(x)) if isinstance(x, int | float | np.number) else str(x)


def _fmt_steps(x: float, _pos: Any = None) -> str:
    """Axis ticks as 250k / 1.5M, readable at paper size (no 1e5 offset text)."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:g}k"
    return f"{x:g}"


def _method_labels(df: pd.DataFrame) -> pd.Series:
    """Method label = algo, plus "(L=.., σ=..)" for the axes an algo sweeps within some env.

    Per-env presets (one sigma per env) do not split a method; a sweep (several values in one
    env) does, so every configuration gets its own curve.
    """
    labels = df["algo"].copy()
    for algo, g in df.groupby("algo", sort=False):
        parts: list[tuple[str, str]] = []
        for col, sym in CONFIG_AXES:
            if col in g.columns and g.groupby("env")[col].nunique(dropna=False).max() > 1:
                parts.append((col, sym))
        if not parts:
            continue
        pieces = [
            sym + "=" + g[col].map(lambda v: _fmt_val(v) if pd.notna(v) else "?").astype(str)
            for col, sym in parts
        ]
        suffix = pieces[0]
        for piece in pieces[1:]:
            suffix = suffix + ", " + piece
        labels.loc[g.index] = algo + " (" + suffix + ")"
    return labels


@dataclass
class _Run:
    env: str
    method: str
    seed: int
    steps: np.ndarray
    raw: np.ndarray
    score: np.ndarray
    n_evals: int
    n_nan: int
    complete: bool = True
    state: str | None = None
    budget: float | None = None


@dataclass
class _Data:
    """Everything the tables and figures need, computed once."""

    df: pd.DataFrame
    runs: dict[tuple[str, str, int], _Run]
    runs_table: pd.DataFrame
    norms: dict[str, _Norm]
    scores: dict[str, tuple[float, float]]
    sources: dict[str, str]
    methods: list[str]
    info: dict[str, dict[str, Any]]
    bases: list[str]
    mode: str
    notes: list[str] = field(default_factory=list)

    def envs(self, tabular: bool | None = None) -> list[str]:
        envs = sorted(self.runs_table["env"].unique())
        if tabular is None:
            return envs
        return [e for e in envs if (e == TABULAR_ENV) == tabular]

    def methods_in(self, env: str) -> list[str]:
        present = set(self.runs_table.loc[self.runs_table["env"] == env, "method"])
        return [m for m in self.methods if m in present]

    def group(self, env: str, method: str, complete_only: bool = False) -> list[_Run]:
        out = [r for (e, m, _), r in self.runs.items() if e == env and m == method]
        out = [r for r in out if r.steps.size]
        if complete_only:
            out = [r for r in out if r.complete]
        return sorted(out, key=lambda r: r.seed)

    def final_scores(self, env: str, method: str, raw: bool = False) -> np.ndarray:
        t = self.runs_table
        sel = t[(t["env"] == env) & (t["method"] == method) & t["complete"]]
        vals = sel["final_raw" if raw else "final_score"].to_numpy(dtype=float)
        return vals[np.isfinite(vals)]

    def pairs(self) -> list[tuple[str, str]]:
        """(X+soar method, X baseline method) for every SOAR method whose base is present."""
        out = []
        for m in self.methods:
            if not self.info[m]["soar"]:
                continue
            base = self.info[m]["base"]
            for b in self.methods:
                if not self.info[b]["soar"] and self.info[b]["algo"] == base and _compatible(
                    self.info[m]["match"], self.info[b]["match"]
                ):
                    out.append((m, b))
        return out


def _mark_complete(runs: dict[tuple[str, str, int], _Run]) -> list[str]:
    """Decide which runs are finished; returns notes for groups with no finished run.

    A run from a result folder is complete when its last evaluation reaches the budget in its
    config.json, or its status.json says done; one without that information (a table) when it
    ends at >= 95% of the longest run of its env and method. A group with no complete run at all
    (a sweep still running) falls back to the 95% rule so that a progress report still shows it.
    """
    groups: dict[tuple[str, str], list[_Run]] = {}
    for r in runs.values():
        groups.setdefault((r.env, r.method), []).append(r)
    notes = []
    for (env, method), rs in groups.items():
        with_data = [r for r in rs if r.steps.size]
        longest = max((r.steps[-1] for r in with_data), default=float("nan"))

        def by_length(r: _Run, longest: float = longest) -> bool:
            return bool(r.steps.size and r.steps[-1] >= COMPLETE_FRACTION * longest - 1e-9)

        for r in rs:
            if not r.steps.size:
                r.complete = False
            elif r.budget is not None and math.isfinite(r.budget):
                r.complete = bool(r.steps[-1] >= r.budget - 1e-9) or r.state == "done"
            elif r.state is not None and r.state != "unknown":
                r.complete = r.state == "done"
            else:
                r.complete = by_length(r)
        if with_data and not any(r.complete for r in rs):
            for r in rs:
                r.complete = by_length(r)
            notes.append(
                f"{env} / {method}: no finished run yet; its scores use the runs that reached "
                f"{longest:,.0f} steps so far (provisional)"
            )
    return notes


def _compatible(a: dict[str, set], b: dict[str, set]) -> bool:
    """Two methods agree on an axis when their value sets overlap or either has none."""
    return all(not a.get(k) or not b.get(k) or a[k] & b[k] for k in set(a) | set(b))


def _final_of(values: np.ndarray) -> float:
    """Mean of the last ceil(10%) of the non-NaN evaluations (at least the last one)."""
    v = values[~np.isnan(values)]
    if v.size == 0:
        return float("nan")
    k = max(1, math.ceil(FINAL_FRACTION * v.size))
    return float(v[-k:].mean())


def _prepare(
    df: pd.DataFrame,
    scores: dict[str, tuple[float, float]],
    sources: dict[str, str],
    mode: str,
    warnings: list[str],
) -> _Data:
    df = df.copy()
    df["method"] = _method_labels(df)
    norms = _make_norms(df["env"].unique(), scores, mode, warnings)
    runs: dict[tuple[str, str, int], _Run] = {}
    for (env, method, seed), g in df.groupby(["env", "method", "seed"], sort=True):
        n_nan = int(g["det_return"].isna().sum())
        valid = g[g["det_return"].notna()]
        # several rows at one step (e.g. two configs folded into one label): average them
        per_step = valid.groupby("step")["det_return"].mean()
        steps = per_step.index.to_numpy(dtype=float)
        raw = per_step.to_numpy(dtype=float)
        run = _Run(env, method, int(seed), steps, raw, norms[env](raw), len(g), n_nan)
        if "run_state" in g.columns and g["run_state"].notna().any():
            run.state = str(g["run_state"].dropna().iloc[0])
        if "run_budget" in g.columns and g["run_budget"].notna().any():
            run.budget = float(pd.to_numeric(g["run_budget"], errors="coerce").max())
        runs[(env, method, int(seed))] = run
    notes = _mark_complete(runs)
    rows = []
    for r in runs.values():
        final_raw = _final_of(r.raw)
        rows.append(
            {
                "env": r.env,
                "method": r.method,
                "seed": r.seed,
                "n_evals": r.n_evals,
                "n_nan": r.n_nan,
                "first_step": r.steps[0] if r.steps.size else np.nan,
                "last_step": r.steps[-1] if r.steps.size else np.nan,
                "complete": r.complete,
                "state": r.state,
                "budget": r.budget,
                "final_raw": final_raw,
                "final_score": float(norms[r.env](final_raw)),
            }
        )
    runs_table = pd.DataFrame(rows)
    info: dict[str, dict[str, Any]] = {}
    for method, g in df.groupby("method", sort=False):
        first = g.iloc[0]
        info[str(method)] = {
            "algo": str(first["algo"]),
            "base": str(first["base_algo"]),
            "soar": bool(first["soar"]),
            # values of the non-SOAR axes, so that X+soar (experts=1) pairs with X (experts=1)
            "match": {
                c: set(g[c].dropna().tolist()) for c in PAIR_AXES if c in g.columns
            },
        }
    bases = sorted({i["base"] for i in info.values()}, key=_base_order)
    axes = [c for c, _ in CONFIG_AXES if c in df.columns]
    first_rows = df.groupby("method", sort=False)[axes].first() if axes else None

    def config_key(m: str) -> tuple:
        if first_rows is None:
            return ()
        vals = first_rows.loc[m]
        return tuple(
            (2, 0.0, "") if pd.isna(v)
            else (0, float(v), "") if isinstance(v, int | float | np.number)
            else (1, 0.0, str(v))
            for v in vals
        )  # fmt: skip

    methods = sorted(
        info,
        key=lambda m: (
            _base_order(info[m]["base"]), info[m]["soar"], info[m]["algo"], config_key(m), m
        ),
    )
    return _Data(df, runs, runs_table, norms, scores, sources, methods, info, bases, mode, notes)


def _base_order(base: str) -> tuple[int, str]:
    return (KNOWN_BASES.index(base) if base in KNOWN_BASES else len(KNOWN_BASES), base)


# ----------------------------------------------------------------------------- curves


def _interp_rows(
    parts: Sequence[tuple[np.ndarray, np.ndarray]], grid: np.ndarray
) -> np.ndarray:
    """Each (steps, values) linearly interpolated onto grid; NaN outside its own range."""
    out = np.full((len(parts), grid.size), np.nan)
    for i, (s, v) in enumerate(parts):
        if s.size:
            out[i] = np.interp(grid, s, v, left=np.nan, right=np.nan)
    return out


def _curve_matrix(
    runs: Sequence[_Run], common: bool, value: str = "score"
) -> tuple[np.ndarray, np.ndarray]:
    """(grid, matrix seeds x grid). ``common`` restricts to the range all runs cover (no NaN);
    otherwise the union of all steps with NaN where a run has no data."""
    parts = [(r.steps, getattr(r, value)) for r in runs if r.steps.size]
    if not parts:
        return np.array([]), np.zeros((0, 0))
    grid = np.unique(np.concatenate([s for s, _ in parts]))
    if common:
        lo = max(s[0] for s, _ in parts)
        hi = min(s[-1] for s, _ in parts)
        grid = grid[(grid >= lo) & (grid <= hi)]
    return grid, _interp_rows(parts, grid)


def _t_band(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Seed mean, lower, upper 95% t band and count per column (NaN-aware)."""
    n = np.sum(~np.isnan(matrix), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nanmean(np.where(n[None, :] > 0, matrix, 0.0), axis=0)
        mean = np.where(n > 0, mean, np.nan)
        cols = range(matrix.shape[1])
        sd = np.array([np.nanstd(matrix[:, j], ddof=1) if n[j] > 1 else np.nan for j in cols])
        half = stats.t_quantile_975(np.maximum(n - 1, 0)) * sd / np.sqrt(np.maximum(n, 1))
    return mean, mean - half, mean + half, n


def _env_average_parts(
    data: _Data, method: str, envs: Sequence[str]
) -> tuple[np.ndarray, list[np.ndarray], list[str]] | None:
    """Common grid (up to the shortest env curve) and per-env seed matrices on it."""
    per_env = []
    used = []
    for env in envs:
        grid, mat = _curve_matrix(data.group(env, method, complete_only=True), common=True)
        if grid.size:
            per_env.append((grid, mat))
            used.append(env)
    if not per_env:
        return None
    lo = max(g[0] for g, _ in per_env)
    hi = min(g[-1] for g, _ in per_env)
    grid = np.unique(np.concatenate([g for g, _ in per_env]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    if grid.size == 0:
        return None
    mats = [np.array([np.interp(grid, g, row) for row in m]) for g, m in per_env]
    return grid, mats, used


# ----------------------------------------------------------------------------- tables


def _final_scores_table(data: _Data, n_boot: int, seed: int) -> pd.DataFrame:
    rows = []
    for env in data.envs():
        norm = data.norms[env]
        for m in data.methods_in(env):
            vals = data.final_scores(env, m)
            ci = stats.stratified_bootstrap_ci([vals], "iqm", n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": env,
                    "method": m,
                    "normalization": norm.label,
                    "n_seeds": int(vals.size),
                    "mean": float(vals.mean()) if vals.size else np.nan,
                    "iqm": ci.point,
                    "ci_low": ci.low,
                    "ci_high": ci.high,
                }
            )
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    for m in data.methods:
        tasks = [data.final_scores(e, m) for e in scored if m in data.methods_in(e)]
        tasks = [t for t in tasks if t.size]
        if not tasks:
            continue
        ci = stats.stratified_bootstrap_ci(tasks, "iqm", n_boot=n_boot, seed=seed)
        rows.append(
            {
                "env": "all",
                "method": m,
                "normalization": data.mode,
                "n_seeds": int(sum(t.size for t in tasks)),
                "mean": stats.aggregate_mean(tasks),
                "iqm": ci.point,
                "ci_low": ci.low,
                "ci_high": ci.high,
            }
        )
    return pd.DataFrame(rows, columns=FINAL_COLUMNS)


def _se_row(
    env: str,
    method: str,
    baseline: str,
    m_parts: tuple[np.ndarray, list[np.ndarray]],
    b_parts: tuple[np.ndarray, list[np.ndarray]],
    target: float | None,
    n_boot: int,
    seed: int,
) -> dict[str, Any]:
    res = stats.sample_efficiency_ratio(
        [(m_parts[0], m) for m in m_parts[1]],
        [(b_parts[0], b) for b in b_parts[1]],
        target=target,
        n_boot=n_boot,
        seed=seed,
    )
    return {
        "env": env,
        "method": method,
        "baseline": baseline,
        "target": res.target,
        "steps_baseline": res.steps_baseline,
        "steps_method": res.steps_method,
        "ratio": res.ratio,
        "ci_low": res.ci_low,
        "ci_high": res.ci_high,
    }


def _sample_efficiency_tables(
    data: _Data, threshold: float, n_boot: int, seed: int
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(sample_efficiency, steps_to_threshold) for every X+soar / X pair."""
    se_rows, th_rows = [], []
    envs = data.envs(tabular=False)
    for m, b in data.pairs():
        both = [e for e in envs if m in data.methods_in(e) and b in data.methods_in(e)]
        for env in both:
            pm = _curve_matrix(data.group(env, m, complete_only=True), common=True)
            pb = _curve_matrix(data.group(env, b, complete_only=True), common=True)
            if not pm[0].size or not pb[0].size:
                continue
            mp, bp = (pm[0], [pm[1]]), (pb[0], [pb[1]])
            se_rows.append(_se_row(env, m, b, mp, bp, None, n_boot, seed))
            if data.norms[env].scored:
                th_rows.append(_se_row(env, m, b, mp, bp, threshold, n_boot, seed))
        scored = [e for e in both if data.norms[e].scored]
        if not scored:
            continue
        am = _env_average_parts(data, m, scored)
        ab = _env_average_parts(data, b, scored)
        if am is None or ab is None:
            continue
        common = sorted(set(am[2]) & set(ab[2]))
        if common != am[2] or common != ab[2]:
            am = _env_average_parts(data, m, common)
            ab = _env_average_parts(data, b, common)
            if am is None or ab is None:
                continue
        se_rows.append(_se_row("all", m, b, am[:2], ab[:2], None, n_boot, seed))
        th_rows.append(_se_row("all", m, b, am[:2], ab[:2], threshold, n_boot, seed))
    return pd.DataFrame(se_rows, columns=SE_COLUMNS), pd.DataFrame(th_rows, columns=SE_COLUMNS)


def _poi_table(data: _Data, n_boot: int, seed: int) -> pd.DataFrame:
    """P(X+soar > X) on raw final returns (rank-based, so per-env normalisation is moot)."""
    rows = []
    envs = data.envs(tabular=False)
    for m, b in data.pairs():
        xs, ys = [], []
        for env in envs:
            x, y = data.final_scores(env, m, raw=True), data.final_scores(env, b, raw=True)
            if not (x.size and y.size):
                continue
            ci = stats.probability_of_improvement_ci([x], [y], n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": env, "method": m, "baseline": b, "n_method": x.size,
                    "n_baseline": y.size, "poi": ci.point, "ci_low": ci.low, "ci_high": ci.high,
                }  # fmt: skip
            )
            xs.append(x)
            ys.append(y)
        if xs:
            ci = stats.probability_of_improvement_ci(xs, ys, n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": "all", "method": m, "baseline": b,
                    "n_method": int(sum(x.size for x in xs)),
                    "n_baseline": int(sum(y.size for y in ys)),
                    "poi": ci.point, "ci_low": ci.low, "ci_high": ci.high,
                }  # fmt: skip
            )
    return pd.DataFrame(rows, columns=POI_COLUMNS)


def _ablation_table(data: _Data) -> pd.DataFrame:
    """Final score per swept value of critics (L) or clip (sigma), per env and base method."""
    t = data.runs_table.merge(
        data.df.groupby(["env", "method", "seed"], as_index=False)[
            ["critics", "clip", "base_algo", "soar"]
        ].first(),
        on=["env", "method", "seed"],
    )
    t = t[t["soar"] & t["complete"] & (t["env"] != TABULAR_ENV) & np.isfinite(t["final_score"])]
    rows = []
    for axis in ("critics", "clip"):
        for (env, base), g in t.groupby(["env", "base_algo"], sort=True):
            if g[axis].nunique() < 2:
                continue
            for (crit, clip), h in g.groupby(["critics", "clip"], dropna=False, sort=True):
                v = h["final_score"].to_numpy(dtype=float)
                mean = float(v.mean())
                if v.size > 1:
                    half = float(stats.t_quantile_975(v.size - 1)) * v.std(ddof=1) / math.sqrt(
                        v.size
                    )
                else:
                    half = float("nan")
                rows.append(
                    {
                        "env": env, "base_algo": base, "axis": axis, "critics": crit,
                        "clip": clip, "normalization": data.norms[env].label,
                        "n_seeds": int(v.size), "mean": mean, "ci_low": mean - half,
                        "ci_high": mean + half,
                    }  # fmt: skip
                )
    return pd.DataFrame(rows, columns=ABLATION_COLUMNS)


# ----------------------------------------------------------------------------- styling


def _darker(color: str, factor: float = 0.65) -> tuple[float, float, float]:
    r, g, b = matplotlib.colors.to_rgb(color)
    return (r * factor, g * factor, b * factor)


def _styles(data: _Data) -> dict[str, dict[str, Any]]:
    """Colour per BASE method; X solid, X+soar the same hue darker and dashed."""
    out = {}
    soar_seen: dict[str, int] = {}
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
        else:
            out[m] = {"color": color, "linestyle": "-", "marker": "o"}
    return out


def _axis_label(norm: str) -> str:
    return {
        "d4rl": "normalised return, d4rl: (R - random)/(expert - random)",
        "expert": "normalised return, expert: R / expert",
        "raw": "deterministic return (raw, unnormalised)",
    }[norm]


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


def _fig_learning_curves(data: _Data, out: Path) -> list[Path]:
    """(a) one panel per env: raw seed-mean return with a 95% t band, n seeds in the legend."""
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


# ----------------------------------------------------------------------------- report.md


def _fmt_cell(x: Any, steps: bool = False) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool | np.bool_):
        return str(bool(x))
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        if math.isnan(x):
            return "never" if steps else "—"
        if math.isinf(x):
            return "∞" if x > 0 else "-∞"
        if steps:
            return f"{x:,.0f}"
        if abs(x) >= 1000:
            return f"{x:,.0f}"
        return f"{x:.3g}" if abs(x) < 1 else f"{x:.4g}"
    return str(x).replace("|", "\\|")


def _md_table(df: pd.DataFrame, step_cols: Sequence[str] = ()) -> str:
    if df.empty:
        return "_(no rows)_\n"
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        cells = [_fmt_cell(v, c in step_cols) for c, v in zip(cols, row, strict=True)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _missing_notes(data: _Data, se: pd.DataFrame, th: pd.DataFrame) -> list[str]:
    """Everything missing or partial, one line each (also returned as summary warnings)."""
    notes: list[str] = []
    t = data.runs_table
    for env in data.envs():
        et = t[t["env"] == env]
        expected = set(et["seed"])
        for m in data.methods_in(env):
            have = set(et.loc[et["method"] == m, "seed"])
            miss = sorted(expected - have)
            if miss:
                notes.append(
                    f"{env} / {m}: missing seed(s) {', '.join(map(str, miss))} "
                    f"(has {len(have)} of the {len(expected)} seeds seen in this env)"
                )
    notes += data.notes
    for (env, m), g in t.groupby(["env", "method"], sort=True):
        part = g[~g["complete"]]
        longest = g["last_step"].max()
        for _, r in part.iterrows():
            last = "no valid evaluation" if pd.isna(r["last_step"]) else f"{r['last_step']:,.0f}"
            of = r["budget"] if pd.notna(r["budget"]) else longest
            state = f"status {r['state']}, " if isinstance(r["state"], str) else ""
            notes.append(
                f"{env} / {m} seed {r['seed']}: partial run ({state}last step {last} of "
                f"{of:,.0f}); drawn in learning curves, left out of final scores"
            )
        done = g[g["complete"]]
        if done["last_step"].nunique() > 1:
            notes.append(
                f"{env} / {m}: finished runs of different lengths "
                f"({done['last_step'].min():,.0f}–{done['last_step'].max():,.0f} steps)"
            )
    budgets = t.groupby(["env", "method"])["last_step"].max()
    for env in data.envs():
        b = budgets.loc[env] if env in budgets.index.get_level_values(0) else pd.Series()
        if b.nunique() > 1:
            desc = ", ".join(f"{m} {v:,.0f}" for m, v in b.items())
            notes.append(f"{env}: methods ran for different numbers of steps ({desc})")
    envs = data.envs(tabular=False)
    if len(envs) > 1:
        by_envs: dict[tuple[str, ...], list[str]] = {}
        for m in data.methods:
            present = tuple(e for e in envs if m in data.methods_in(e))
            if present and len(present) < len(envs):
                by_envs.setdefault(present, []).append(m)
        for present, ms in by_envs.items():
            only = "only in" if len(present) == 1 else "in"
            missing = ", ".join(e for e in envs if e not in present)
            notes.append(
                f"present {only} {', '.join(present)} (missing in {missing}; cross-env "
                f"aggregates cover fewer envs): {', '.join(ms)}"
            )
    for _, r in t[t["n_nan"] > 0].iterrows():
        notes.append(
            f"{r['env']} / {r['method']} seed {r['seed']}: {r['n_nan']} of {r['n_evals']} "
            "evaluation(s) with NaN return (ignored)"
        )
    for env in data.envs():
        if not data.norms[env].scored:
            notes.append(
                f"{env}: no expert/random scores; raw returns reported, left out of `all`"
            )
    for m in data.methods:
        if data.info[m]["soar"] and not any(p[0] == m for p in data.pairs()):
            notes.append(f"{m}: no baseline {data.info[m]['base']} in the results; no pair")
    for name, table in (("sample_efficiency", se), ("steps_to_threshold", th)):
        never: dict[tuple[str, str], list[str]] = {}
        for _, r in table.iterrows():
            if pd.isna(r["steps_method"]):
                never.setdefault((r["method"], "method"), []).append(r["env"])
            if pd.isna(r["steps_baseline"]):
                never.setdefault((r["baseline"], "baseline"), []).append(r["env"])
        for (m, role), where in never.items():
            what = "ratio NaN" if role == "method" else "ratio undefined"
            label = m if role == "method" else f"baseline {m}"
            notes.append(
                f"{name}: {label} never reaches the target in "
                f"{', '.join(dict.fromkeys(where))} ({what})"
            )
    return notes


def _env_table(data: _Data) -> pd.DataFrame:
    rows = []
    t = data.runs_table
    for env in data.envs():
        et = t[t["env"] == env]
        e, r = data.scores.get(env, (float("nan"), float("nan")))
        seeds = et.groupby("method")["seed"].nunique()
        rows.append(
            {
                "env": env,
                "expert_return": e,
                "random_return": r,
                "score source": data.sources.get(env, "none"),
                "normalization": data.norms[env].label,
                "budget (max step)": float(et["last_step"].max()),
                "methods": len(seeds),
                "seeds per method": f"{seeds.min()}–{seeds.max()}"
                if seeds.min() != seeds.max()
                else str(seeds.min()),
            }
        )
    return pd.DataFrame(rows)


def _write_report_md(
    out: Path,
    data: _Data,
    inputs: Sequence[Path],
    tables: dict[str, pd.DataFrame],
    figures: dict[str, list[Path]],
    threshold: float,
    notes: list[str],
    load_warnings: list[str],
) -> Path:
    mode = data.mode
    mode_desc = {
        "d4rl": "d4rl: (R − random) / (expert − random); 0 = random policy, 1 = expert",
        "expert": "expert: R / expert (the paper's plots); 0 = zero return, 1 = expert",
    }[mode]
    th_raw = (
        f"{threshold:g} x expert"
        if mode == "expert"
        else f"random + {threshold:g} x (expert - random)"
    )
    md = [
        "# soar report",
        "",
        f"Inputs: {', '.join(f'`{p}`' for p in inputs)}. "
        f"{len(data.runs)} runs, {len(data.envs())} env(s), {len(data.methods)} method(s).",
        "",
        f"**Normalisation: {mode_desc}.** Envs without scores are shown on raw returns.",
        "",
        "**Final score** of a run = mean deterministic return over its last 10% of "
        "evaluations (ceil(0.1 n), at least the last one; NaN evaluations ignored). Runs that "
        "have not reached their configured budget (status not done; for plain tables: ending "
        f"before {COMPLETE_FRACTION:.0%} of the longest run of the same env and method) are "
        "partial: drawn in the learning curves, left out of final scores, sample efficiency "
        "and the across-env average.",
        "",
        "## Environments",
        "",
        "Reference scores, their source, the step budget (largest policy-phase step seen) "
        "and the number of seeds.",
        "",
        _md_table(_env_table(data), step_cols=["budget (max step)"]),
    ]
    captions = {
        "learning_curves": (
            "Learning curves",
            "Deterministic return (raw) per env: seed mean with a 95% Student-t band over "
            "seeds, n = seeds in the legend; dotted lines are the expert and random scores.",
        ),
        "average_normalized": (
            "Across-env average",
            f"Mean over envs with scores of the {mode}-normalised seed-mean return, on a common "
            "step grid up to the shortest env (paper Figure 1 style), with a 95% stratified "
            "bootstrap band.",
        ),
        "final_iqm": (
            "Final-score IQM",
            f"Interquartile mean of the {mode}-normalised final scores of all runs over envs "
            "with scores, with 95% stratified-bootstrap intervals (runs resampled within env).",
        ),
        "probability_of_improvement": (
            "Probability of improvement",
            "P(X+soar > X): chance that a random run of X+soar ends above a random run of X in "
            "the same env (ties 1/2), averaged over envs, with a 95% stratified bootstrap CI.",
        ),
        "ablation_critics": (
            "Ablation: number of critic pairs L",
            "Final score against L for SOAR sweeps (mean over seeds, 95% t CI); the flat line "
            "is the method without SOAR.",
        ),
        "ablation_clip": (
            "Ablation: clip sigma",
            "Final score against sigma (log x) for SOAR sweeps (mean over seeds, 95% t CI); "
            "the flat line is the method without SOAR.",
        ),
        "tabular": (
            "Tabular experiment",
            "Value of the last iterate (solid, 95% t band) and of the mixture of iterates "
            "(dashed) against MDP trajectories used (log x), one line per L and a panel per "
            "optimism rule; the dotted line is the expert value.",
        ),
    }
    md += ["## Figures", ""]
    if not any(figures.values()):
        md += ["_No figure could be drawn from these results._", ""]
    for key, (title, sentence) in captions.items():
        paths = figures.get(key) or []
        png = next((p for p in paths if p.suffix == ".png"), None)
        if png is None:
            continue
        pdf = png.with_suffix(".pdf").name
        md += [f"### {title}", "", sentence, "",
               f"![{title}](figures/{png.name})", "", f"PDF: `figures/{pdf}`", ""]  # fmt: skip
    md += [
        "## Tables",
        "",
        "### Final scores (`tables/final_scores.csv`)",
        "",
        f"Per env and method: number of complete seeds, mean and IQM of the final score "
        f"(normalisation column: {mode}, or raw where an env has no scores) and the 95% "
        "bootstrap interval of the IQM; `all` rows aggregate over envs with scores "
        "(stratified bootstrap; mean = mean of per-env means; tabular-hard excluded).",
        "",
        _md_table(tables["final_scores"]),
        "### Sample efficiency (`tables/sample_efficiency.csv`)",
        "",
        "Steps X+soar needs to reach the final seed-mean return of X (target, normalised; raw "
        "for envs without scores), divided by the steps X needs (first crossing, linear "
        "interpolation between evaluations); `all` uses the across-env average normalised "
        "curve, i.e. the paper's \"half the episodes\" number. CI: 95% bootstrap over seeds "
        "(target recomputed per replicate); ∞ = the method misses the target in more than "
        "2.5% of replicates; `never`/— = not reached.",
        "",
        _md_table(tables["sample_efficiency"], step_cols=["steps_baseline", "steps_method"]),
        f"### Steps to {threshold:g} of expert (`tables/steps_to_threshold.csv`)",
        "",
        f"Same columns with target = {threshold:g} on the {mode}-normalised scale "
        f"(raw return {th_raw}); envs with scores only.",
        "",
        _md_table(tables["steps_to_threshold"], step_cols=["steps_baseline", "steps_method"]),
        "### Probability of improvement (`tables/probability_of_improvement.csv`)",
        "",
        "P(X+soar > X) per env and over envs (`all`), with 95% stratified bootstrap CI.",
        "",
        _md_table(tables["probability_of_improvement"]),
    ]
    if not tables["ablation"].empty:
        md += [
            "### Ablation (`tables/ablation.csv`)",
            "",
            "Final score per swept L (critics) or sigma (clip) value: mean over seeds, 95% t CI.",
            "",
            _md_table(tables["ablation"]),
        ]
    md += ["## Missing / partial", ""]
    items = load_warnings + notes
    md += [f"- {n}" for n in items] if items else ["Nothing missing: all runs complete."]
    md.append("")
    path = out / "report.md"
    _atomic_write_text(path, "\n".join(md))
    return path


def _write_empty(out: Path, inputs: Sequence[Path], warnings: list[str], mode: str) -> Path:
    lines = [
        "# soar report",
        "",
        f"Inputs: {', '.join(f'`{p}`' for p in inputs) or '(none)'}.",
        "",
        "**Nothing to report**: no readable result rows (with a non-NaN `det_return`) were "
        f"found. Normalisation would be {mode}.",
        "",
        "## Missing / partial",
        "",
    ]
    lines += [f"- {w}" for w in warnings] or ["- no input files"]
    path = out / "report.md"
    _atomic_write_text(path, "\n".join(lines) + "\n")
    return path


# ----------------------------------------------------------------------------- entry point


def build_report(
    inputs: Sequence[Path],
    out: Path,
    normalize: str = "d4rl",
    threshold: float = 0.9,
    scores_file: Path | None = None,
    expert_dir: Path = Path("expert_data"),
    n_boot: int = 2000,
    seed: int = 0,
) -> ReportSummary:
    """Write report.md, tables/*.csv and figures/*.{png,pdf} under ``out``.

    Raises ValueError (one line) for impossible options; bad or partial data never raises:
    it is described in report.md and in ``summary.warnings``.
    """
    mode = str(normalize).lower()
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
    out = Path(out)
    inputs = [Path(p) for p in inputs]
    out.mkdir(parents=True, exist_ok=True)
    frame, warnings = load_results(inputs)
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
            _atomic_write_csv(pd.DataFrame(columns=cols), path)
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
        _atomic_write_csv(table, path)
        summary.tables[name] = path

    fig_dir = out / "figures"
    figures: dict[str, list[Path]] = {}
    with matplotlib.rc_context(RC):
        figures["learning_curves"] = _fig_learning_curves(data, fig_dir)
        figures["average_normalized"] = _fig_average(data, fig_dir, n_boot, seed)
        figures["final_iqm"] = _fig_iqm(data, final, fig_dir)
        figures["probability_of_improvement"] = _fig_poi(data, poi, fig_dir)
        abl_paths = _fig_ablation(data, abl, fig_dir)
        figures["ablation_critics"] = [p for p in abl_paths if "critics" in p.name]
        figures["ablation_clip"] = [p for p in abl_paths if "clip" in p.name]
        figures["tabular"] = _fig_tabular(data, fig_dir, warnings)

    load_warnings = list(warnings)
    notes = _missing_notes(data, se, th)
    summary.report_md = _write_report_md(
        out, data, inputs, tables, figures, threshold, notes, load_warnings
    )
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
