"""Reading results for `soar report`: loading, cleaning, reference scores, normalisation and
the per-run preparation (``_Data``) that the tables and figures share, plus the seed-curve
helpers and the atomic file writes used by both.

Needs only numpy, pandas and json (no torch, gymnasium or matplotlib). The definitions of
final score, completeness and normalisation are in the docstring of soar_core.report.build.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.data.done import done_problem, run_folders
from soar_core.report import stats

REQUIRED_COLUMNS = ("env", "algo", "seed", "step", "det_return")
TABULAR_ENV = "tabular-hard"
NORMALIZATIONS = ("d4rl", "expert")
FINAL_FRACTION = 0.1
COMPLETE_FRACTION = 0.95

# Base methods in a fixed order so colours follow the paper's list; unknown names go last.
KNOWN_BASES = (
    "ml-irl", "ml-irl-sa", "rkl", "csil", "gail", "sqil", "opt-ail", "opt-ail-sa", "bc", "tabular",
)  # fmt: skip
# Columns that tell runs of one algo apart (grid axes of a sweep) and their short labels.
# Numeric ones are coerced to numbers; "experts" is the number of expert trajectories.
CONFIG_AXES = (("critics", "L"), ("clip", "σ"), ("optimism", "opt"), ("trajectory", "traj"),
               ("experts", "experts"), ("critic_reward", "critic reward"), ("precision", "prec"),
               ("ensemble", "ens"))
NUMERIC_AXES = ("critics", "clip", "experts")
PAIR_AXES = ("optimism", "trajectory", "experts", "critic_reward", "precision",
             "ensemble")  # X+soar / X agree
ENV_REWARD_TAG = " [env-reward critics]"  # the paper-code mode, named in every label that has it


# ----------------------------------------------------------------------------- atomic io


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
    configs: dict[str, dict[str, Any]] = {}  # run_id -> flattened config.json
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            runs, _ = run_folders(p, recursive=True)  # symlinked folders followed, as status does
            files = [d / "curve.parquet" for d in runs if (d / "curve.parquet").is_file()]
            for d in runs:
                if not (d / "curve.parquet").is_file() and (d / "status.json").exists():
                    warnings.append(
                        f"run {d.name}: no curve.parquet yet "
                        f"(status: {_status_of(d / 'status.json')})"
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
                    if df["run_budget"].notna().all():  # a soar run: complete as `soar status`
                        df["run_problem"] = done_problem(f.parent) or ""  # decides it
                    cfg = _read_config(f.parent / "config.json")
                    if cfg and "run_id" in df.columns and len(df["run_id"].dropna()):
                        configs[str(df["run_id"].dropna().iloc[0])] = cfg
                    for key, value in _run_scores(f.parent / "provenance.json").items():
                        df[key] = value
                frames.append(df)
    if not frames:
        return pd.DataFrame(columns=list(REQUIRED_COLUMNS)), warnings
    # all-NaN optional columns would make concat guess dtypes; required ones must stay
    frames = [
        f.drop(columns=[c for c in f.columns if c not in REQUIRED_COLUMNS and f[c].isna().all()])
        for f in frames
    ]
    df = pd.concat(frames, ignore_index=True, sort=False)
    return _clean(df, warnings, configs), warnings


def _run_scores(path: Path) -> dict[str, float]:
    """The expert and random scores of the data a run trained on, from its provenance.json."""
    try:
        expert = json.loads(path.read_text()).get("expert_data") or {}
        out = {k: float(expert[k]) for k in ("expert_return", "random_return")
               if expert.get(k) is not None}
    except Exception:  # noqa: BLE001 - optional information
        return {}
    return out if "expert_return" in out else {}


def _read_config(path: Path) -> dict[str, Any] | None:
    try:
        obj = json.loads(path.read_text())
    except Exception:  # noqa: BLE001 - optional information
        return None
    return _flat(obj) if isinstance(obj, dict) else None


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _config_fields(flat: dict[str, Any]) -> dict[str, Any]:
    """A configuration's identity: its config.json less the seed and what is not part of a run
    id (the device, when checkpoints are taken), old spellings read as today's names."""
    from soar_core.config import CHECKPOINT_FIELDS, RENAMED

    old_names = {old: new for new, old in RENAMED.items()}
    ignored = {"seed", "device", *(f"loop.{k}" for k in CHECKPOINT_FIELDS)}
    same = {old_names.get(k, k): v for k, v in flat.items()}
    return {k: v for k, v in same.items() if k not in ignored}


def _keep_run_ids_apart(df: pd.DataFrame, group: list[str], configs: dict[str, dict[str, Any]],
                        warnings: list[str]) -> pd.DataFrame:
    """Runs of different configurations (the run id less the seed: another budget, another
    hyperparameter) for one env/algo/axes are different lines, never one merged curve: each
    configuration gets a `variant` naming what differs between the configurations (from the
    runs' config.json), the same for all its seeds. Fields only some configs record (a field
    added later) tell nothing apart. Runs without a config.json are told apart only where one
    seed has several run ids."""
    df = df.copy()
    df["variant"] = ""
    named: set[str] = set()
    split_rows = 0
    for _, g in df.groupby(group, dropna=False):
        g_ids = g["run_id"].astype(str)
        fields = {i: _config_fields(configs[i]) for i in g_ids.unique() if configs.get(i)}
        common = set.intersection(*(set(f) for f in fields.values())) if fields else set()
        key = {i: json.dumps({k: f[k] for k in sorted(common)}, default=str)
               for i, f in fields.items()}
        unknown = sorted(set(g_ids.unique()) - set(key))
        per_seed = g.groupby("seed")["run_id"].nunique().max() > 1
        if len(set(key.values())) + bool(unknown) <= 1 and not (unknown and per_seed):
            continue
        differ = sorted(k for k in common
                        if len({json.dumps(f[k], default=str) for f in fields.values()}) > 1)
        named.update(differ[:3])
        for i in g_ids.unique():
            if i in key:
                tag = ", ".join(f"{k}={fields[i][k]}" for k in differ[:2]) or "config.json"
            else:
                tag = f"run {i}"
            df.loc[g.index[g_ids == i], "variant"] = tag
        split_rows += len(g)
    if not split_rows:
        return df
    what = ", ".join(sorted(named)) or "fields not recorded in the rows (see their config.json)"
    warnings.append(f"{split_rows} row(s): one env/algo with several configurations; kept as "
                    f"separate lines, differing in {what}")
    return df


def _clean(df: pd.DataFrame, warnings: list[str],
           configs: dict[str, dict[str, Any]] | None = None) -> pd.DataFrame:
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
    if "ensemble" in df.columns:  # rows written before the column: the independent ensemble
        df["ensemble"] = df["ensemble"].fillna("independent")
    for col, _ in CONFIG_AXES:
        if col in NUMERIC_AXES and col in df.columns:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
        elif col in df.columns:
            df[col] = df[col].astype("string").str.strip().astype(object)
    axes = [c for c, _ in CONFIG_AXES if c in df.columns]
    key = ["env", "algo", *axes, "seed", "step"] + (["run_id"] if "run_id" in df.columns else [])
    dup = df.duplicated(subset=key, keep="last")
    if dup.any():
        warnings.append(
            f"{int(dup.sum())} duplicate evaluation row(s) (same env/algo/config/seed/step) "
            "dropped, keeping the last one read"
        )
        df = df[~dup]
    if "run_id" in df.columns:
        df = _keep_run_ids_apart(df, ["env", "algo", *axes], configs or {}, warnings)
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
                sources[env] = "the runs (their provenance.json or rows)"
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
    return scores, sources, warnings


def load_scores(
    envs: Iterable[str],
    expert_dir: Path = Path("expert_data"),
    scores_file: Path | None = None,
    frame: pd.DataFrame | None = None,
) -> dict[str, tuple[float, float]]:
    """env -> (expert_return, random_return); ``scores_file`` overrides the scores the runs carry
    (their provenance.json, or expert/random columns of imported rows), which override
    ``EXPERT_DIR/<env>/meta.json``. Envs with no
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
    (`results.done_problem`: status done, the whole finite curve of its run id up to the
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
                r.complete = by_length(r)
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


