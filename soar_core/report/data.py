"""The per-run preparation (``_Data``) that the tables and figures share: normalisation,
completeness, final scores, method labels, and the seed-curve helpers (interpolation onto
common steps, t bands, the across-env average).

Needs only numpy and pandas (no torch, gymnasium or matplotlib)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from soar_core.report import stats
from soar_core.report.load import (
    COMPLETE_FRACTION,
    CONFIG_AXES,
    ENV_REWARD_TAG,
    FINAL_FRACTION,
    KNOWN_BASES,
    PAIR_AXES,
    TABULAR_ENV,
)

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



def _method_labels(df: pd.DataFrame) -> pd.Series:
    """Method label = algo, plus "(L=.., σ=..)" for the axes an algo sweeps within some env.

    Per-env presets (one sigma per env) do not split a method; a sweep (several values in one
    env) does, so every configuration gets its own curve.
    """
    labels = df["algo"].copy()
    for algo, g in df.groupby("algo", sort=False):
        parts: list[tuple[str, str]] = []
        for col, sym in CONFIG_AXES:
            if col == "critic_reward":
                continue  # tagged below, whether or not it is swept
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
    if "critic_reward" in df.columns:
        env_critics = df["critic_reward"].astype(str) == "env"
        labels.loc[env_critics] = labels.loc[env_critics] + ENV_REWARD_TAG
    if "variant" in df.columns:
        v = df["variant"].fillna("").astype(str)
        labels.loc[v != ""] = labels.loc[v != ""] + " {" + v[v != ""] + "}"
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
    provisional: bool = False  # counted complete only because its group has no finished run
    state: str | None = None
    budget: float | None = None
    problem: str | None = None  # a run folder's: why it is not done ("" = done); None: a table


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

    def provisional(self, env: str, method: str) -> bool:
        """Whether env/method's final scores are provisional (env "all": in any env): none of
        its runs has finished, so they are those of the longest unfinished runs
        (`_mark_complete`)."""
        t = self.runs_table
        rows = (t["method"] == method) & ((t["env"] == env) | (env == "all"))
        return bool(t.loc[rows, "provisional"].any())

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

    A run from a result folder is complete when it is done as every command decides it
    (`done.done_problem`: status done, the whole finite curve of its run id up to the
    budget); one without that information (a table) when it ends at >= 95% of the longest run of
    its env and method. A group with no complete run at all (a sweep still running) falls back
    to the 95% rule so that a progress report still shows it, except for runs whose status says
    done but whose curve is not whole (damaged, never provisional).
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
            elif r.problem is not None:  # a run folder: done as every command decides it
                r.complete = r.problem == ""
            elif r.budget is not None and math.isfinite(r.budget):
                r.complete = bool(r.steps[-1] >= r.budget - 1e-9) or r.state == "done"
            elif r.state is not None and r.state != "unknown":
                r.complete = r.state == "done"
            else:
                r.complete = by_length(r)
        if with_data and not any(r.complete for r in rs):
            provisional = [r for r in rs if r.problem is None  # damaged "done" runs stay out
                           or r.state not in ("done", "unknown", None)]
            for r in provisional:
                r.complete = r.provisional = by_length(r)
            if provisional:
                notes.append(
                    f"{env} / {method}: no finished run yet; its scores use the runs that "
                    f"reached {longest:,.0f} steps so far (provisional)"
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
        if "run_problem" in g.columns and g["run_problem"].notna().any():
            problems = [str(v) for v in g["run_problem"].dropna().unique() if v]
            run.problem = problems[0] if problems else ""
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
                "provisional": r.provisional,
                "state": r.state,
                "budget": r.budget,
                "problem": r.problem or "",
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
            "departs": bool(str(first.get("departs", "") or "")),  # a remedy, another ensemble
            # values of the non-SOAR axes and the configuration (`variant`, named without the
            # SOAR switch), so that X+soar (experts=1) pairs with X (experts=1) of its config
            "match": {
                c: set(g[c].dropna().tolist()) for c in (*PAIR_AXES, "variant") if c in g.columns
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
            _base_order(info[m]["base"]), info[m]["soar"], info[m]["algo"], info[m]["departs"],
            config_key(m), m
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
