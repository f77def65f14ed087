"""Reading results for `soar report`: run folders and tables to one DataFrame of curve rows,
cleaned (one configuration per label, damaged files named, not fatal), and the reference
scores (expert and random returns) that normalise them.

Needs only numpy, pandas and json (no torch, gymnasium or matplotlib). The definitions of
final score, completeness and normalisation are in the docstring of soar_core.report.build."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.data.done import done_problem, run_folders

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
# What the +soar switch sets (runs.resolve): not a difference of configuration between X and X+soar.
SOAR_FIELDS = frozenset({"algo", "soar", "sac.critics", "sac.sigma"})
ENV_REWARD_TAG = " [env-reward critics]"  # the paper-code mode, named in every label that has it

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
    # a field added later with a neutral value: a config written before it ran at that value
    # (not expert_data: its neutral "" means "no expert", which an older imitation run had)
    return {**_paper_way(), **{k: v for k, v in same.items() if k not in ignored}}


def _paper_way() -> dict[str, Any]:
    """The neutral fields that switch a behaviour off (the paper's way): all but expert_data."""
    from soar_core.config import ID_NEUTRAL

    return {k: v for k, v in ID_NEUTRAL.items() if k != "expert_data"}


def fmt_steps(x: float) -> str:
    """A step count as a paper writes it: 250k, 1.5M (axis ticks and variant tags alike)."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:g}k"
    return f"{x:g}"


def _variant_tags(fields: dict[str, dict[str, Any]], differ: list[str]) -> dict[str, str]:
    """Run id -> what sets its configuration apart: the fields that differ between the
    configurations, those at their neutral (off) value left out, so a remedy's line says
    `absorbing=True, steps=150k` and its baseline's `steps=300k` (`absorbing=False` where
    nothing else differs). Where leaving them out would give two configurations one tag, every
    differing field is named."""
    from soar_core.config import ID_NEUTRAL

    def value(v: Any) -> str:  # budgets as a paper writes them: 300k, 1.5M
        if isinstance(v, int) and not isinstance(v, bool) and v >= 10_000 and v % 1000 == 0:
            return fmt_steps(v)
        return str(v)

    def tag(f: dict[str, Any], keys: list[str]) -> str:
        leaves = [k.rsplit(".", 1)[-1] for k in keys]
        short = len(set(leaves)) == len(leaves)  # section prefixes only where a leaf repeats
        return ", ".join(f"{leaf if short else k}={value(f[k])}"
                         for k, leaf in zip(keys, leaves, strict=True))

    tags = {i: tag(f, [k for k in differ if k not in ID_NEUTRAL or f[k] != ID_NEUTRAL[k]]
                   or differ) for i, f in fields.items()}  # all at neutral: say so
    configs = {json.dumps({k: f[k] for k in differ}, default=str) for f in fields.values()}
    if len(set(tags.values())) < len(configs):
        tags = {i: tag(f, differ) for i, f in fields.items()}
    return {i: t or "config.json" for i, t in tags.items()}


def _keep_run_ids_apart(df: pd.DataFrame, group: list[str], configs: dict[str, dict[str, Any]],
                        warnings: list[str]) -> pd.DataFrame:
    """Runs of different configurations (the run id less the seed: another budget, another
    hyperparameter) for one env/base method/axes are different lines, never one merged curve:
    each configuration gets a `variant` naming what differs between the configurations (from the
    runs' config.json), the same for all its seeds. X and X+soar are compared without the SOAR
    switch's own fields (`SOAR_FIELDS`), so a configuration of X+soar and the X it boosts get the
    same variant and pair up (a remedy run on X alone is named, and is nobody's baseline). A
    field added later is read at its neutral value where it has one; other fields only some
    configs record tell nothing apart. Runs without a config.json are told apart only where one
    seed of one algo has several run ids."""
    paper = _paper_way()
    df = df.copy()
    df["variant"] = ""
    df["departs"] = ""  # the fields in which a run leaves the paper's way (no reference curve)
    named: set[str] = set()
    split_rows = 0
    for _, g in df.groupby(group, dropna=False):
        g_ids = g["run_id"].astype(str)
        fields = {i: {k: v for k, v in _config_fields(configs[i]).items()
                      if k not in SOAR_FIELDS} for i in g_ids.unique() if configs.get(i)}
        for i, f in fields.items():
            df.loc[g.index[g_ids == i], "departs"] = ", ".join(k for k, v in paper.items()
                                                                if f[k] != v)
        common = set.intersection(*(set(f) for f in fields.values())) if fields else set()
        key = {i: json.dumps({k: f[k] for k in sorted(common)}, default=str)
               for i, f in fields.items()}
        split = set(g["algo"]) if len(set(key.values())) > 1 else set()
        for algo, ga in g.groupby("algo"):  # runs without a config.json: apart within their algo
            ids = set(ga["run_id"].astype(str))
            unknown = ids - set(key)
            if unknown and (len(ids) > len(unknown)
                            or ga.groupby("seed")["run_id"].nunique().max() > 1):
                split.add(algo)
        if not split:
            continue
        differ = sorted(k for k in common
                        if len({json.dumps(f[k], default=str) for f in fields.values()}) > 1)
        named.update(differ[:3])
        tags = _variant_tags(fields, differ)
        chosen = g["algo"].isin(split)
        for i in g_ids[chosen].unique():
            df.loc[g.index[g_ids == i], "variant"] = tags.get(i, f"run {i}")
        split_rows += int(chosen.sum())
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
        pair_axes = [c for c in axes if c in PAIR_AXES]  # L and sigma: the +soar side's own
        df = _keep_run_ids_apart(df, ["env", "base_algo", *pair_axes], configs or {}, warnings)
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
