"""What "done" means, in one place: `soar run`, `soar status`, `soar show` and `soar report` all
decide a run folder with `done_problem`, and find run folders with `run_folders`.

Needs only pandas, numpy and json (the report imports it and no learner).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

CURVE, CONFIG, STATUS = "curve.parquet", "config.json", "status.json"
REQUIRED_COLUMNS = ("env", "algo", "seed", "step", "det_return")


def read_curve(run_dir: Path) -> pd.DataFrame | None:
    p = run_dir / CURVE
    try:
        return pd.read_parquet(p) if p.exists() else None
    except Exception:
        return None


def read_json_object(path: Path) -> dict[str, Any] | None:
    """A JSON object from path; None when it is missing, unreadable, or not an object."""
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def read_status(run_dir: Path) -> dict[str, Any]:
    """status.json; {"state": "pending"} when absent, {"state": "unknown"} when damaged (invalid
    JSON, not an object, no string state): never trusted, never an exception."""
    p = run_dir / STATUS
    if not p.exists():
        return {"state": "pending"}
    st = read_json_object(p)
    if st is None or not isinstance(st.get("state"), str):
        return {"state": "unknown"}
    return st


def expected_steps(steps: int, iteration_steps: int) -> list[int]:
    """The `step` of every row a finished run of `steps` policy-phase steps has, in order."""
    n = -(-steps // iteration_steps)
    return [min((i + 1) * iteration_steps, steps) for i in range(n)]


def curve_problem(df: pd.DataFrame | None, steps: int, iteration_steps: int | None = None,
                  run_id: str | None = None, seeds: list[int] | None = None) -> str | None:
    """Why `df` is not the complete curve of a run (None: it is). Complete means: readable,
    with the required columns, of this run id only, every iteration's row present up to the
    budget (each seed's, for a tabular folder of `seeds`), and finite returns."""
    if df is None:
        return "the curve is missing or unreadable"
    if df.empty or not set(REQUIRED_COLUMNS) <= set(df.columns):
        return "the curve is empty or lacks the required columns"
    if "run_id" in df.columns:
        ids = set(df["run_id"].astype(str))
        if len(ids) > 1 or (run_id is not None and ids != {run_id}):
            return f"the curve holds rows of another configuration (run id {', '.join(sorted(ids))})"
    step = pd.to_numeric(df["step"], errors="coerce")
    if step.isna().any():
        return "the curve has rows without a step"
    for col in ("det_return", "sto_return"):
        if col in df.columns:
            values = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
            if not np.isfinite(values).all():
                return f"{int((~np.isfinite(values)).sum())} of its {len(df)} {col} values " \
                       f"are not finite"
    if seeds is not None:  # a tabular folder: iterations 1..steps of every seed
        for seed in seeds:
            have = sorted(step[df["seed"] == seed].astype(int))
            if have != list(range(1, steps + 1)):
                return f"seed {seed} has {len(have)} of its {steps} iterations"
        return None
    if iteration_steps is None:  # no iteration length known: the last row decides
        return None if step.max() >= steps else f"it stops at step {int(step.max())} of {steps}"
    want = expected_steps(steps, iteration_steps)
    if sorted(step.astype(int)) != want:
        missing = sorted(set(want) - set(step.astype(int)))
        what = (f"iterations missing (steps {', '.join(map(str, missing[:3]))}"
                f"{', ...' if len(missing) > 3 else ''})" if missing
                else "rows that are not its iterations'")
        return f"it has {len(df)} of its {len(want)} rows: {what}"
    return None


def _budget_of(saved: dict[str, Any]) -> tuple[Any, Any, str | None, list[int] | None]:
    """(steps, iteration steps, run id, tabular seeds) from a config.json's object."""
    if isinstance(saved.get("tabular"), dict):  # soar_cli.tabular_cmd's folders
        import hashlib

        blob = json.dumps(saved, sort_keys=True).encode()
        seeds = saved.get("seeds")
        return (saved["tabular"].get("iterations"), None, hashlib.sha256(blob).hexdigest()[:12],
                seeds if isinstance(seeds, list) else None)
    run_id = saved.get("run_id") if isinstance(saved.get("config"), dict) else None
    cfg = saved["config"] if isinstance(saved.get("config"), dict) else saved  # a training's
    loop = cfg.get("loop") if isinstance(cfg.get("loop"), dict) else {}
    if run_id is None:
        from soar_core.config import RunConfig

        try:
            run_id = RunConfig.from_dict(cfg).run_id()
        except Exception:  # noqa: BLE001 - another soar version's config: the curve's one id
            run_id = None
    return cfg.get("steps"), loop.get("iteration_steps"), run_id, None


def run_curve_problem(run_dir: Path, cfg: Any = None) -> str | None:
    """Why run_dir's curve is not its run's complete curve (None: it is): `curve_problem` with
    the budget, iteration length and run id of `cfg` (a RunConfig), else of its config.json."""
    if cfg is not None:
        steps, per, run_id, seeds = cfg.steps, cfg.loop.iteration_steps, cfg.run_id(), None
    else:
        saved = read_json_object(run_dir / CONFIG)
        if saved is None:
            return f"no readable {CONFIG}"
        steps, per, run_id, seeds = _budget_of(saved)
    if not _positive_int(steps):
        return f"{CONFIG} has no step budget"
    return curve_problem(read_curve(run_dir), steps, per if _positive_int(per) else None, run_id,
                         seeds)


def done_problem(run_dir: Path, cfg: Any = None) -> str | None:
    """None when the run in run_dir is done, else why not: the one definition of done that
    `soar run`, `soar status`, `soar show` and `soar report` share. Done means status.json says
    so (or is damaged: then the curve decides) and `run_curve_problem` finds nothing."""
    state = read_status(run_dir).get("state")
    if state not in ("done", "unknown"):
        return f"its status is {state}"
    return run_curve_problem(run_dir, cfg)


def _positive_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def is_run_folder(d: Path) -> bool:
    """A folder holds a run: a curve, a config.json naming an env (a run's, or an expert
    training's sidecar), or a status.json with a state. Anything else is not listed as one."""
    if (d / CURVE).is_file():
        return True
    cfg = read_json_object(d / CONFIG)
    if cfg is not None and ("env" in cfg or isinstance(cfg.get("config"), dict)):
        return True
    st = read_json_object(d / STATUS)
    return st is not None and isinstance(st.get("state"), str)


def run_folders(root: Path, recursive: bool = False) -> tuple[list[Path], list[Path]]:
    """(run folders, other folders with a config.json or status.json) under root: its children,
    or every folder below it. Symlinked folders are followed (each real folder once), so
    `soar status` and `soar report` see the same runs."""
    runs: list[Path] = []
    junk: list[Path] = []
    seen: set[str] = set()

    def visit(d: Path, depth: int) -> None:
        try:
            real = os.path.realpath(d)
            if real in seen:
                return
            seen.add(real)
            children = sorted(p for p in d.iterdir() if p.is_dir())
        except OSError:
            return
        for c in children:
            if (c / CONFIG).exists() or (c / STATUS).exists() or (c / CURVE).exists():
                (runs if is_run_folder(c) else junk).append(c)
            if recursive:
                visit(c, depth + 1)

    root = Path(root)
    if recursive and (root / CURVE).is_file():  # `soar report RESULTS/<run>`: the run itself
        runs.append(root)
    visit(root, 0)
    return runs, junk
