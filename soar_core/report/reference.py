"""Reference curves to check soar against: the paper's released runs, shipped with soar.

`soar_core/report/paper_curves/` holds every learning curve the IL-SOAR authors released (MIT
licence; README there). Its step axis is the paper's: iteration index x 5000 from 0, so a soar
row at step (it + 1) x 5000 is the paper's it x 5000; `load_reference` shifts it onto soar's
axis. Those runs trained their critics on the environment reward (the public code), which is
what soar's `--critic-reward env` reproduces.

Any table in this format (`--reference FILE`) works the same way. The report code uses this
module; it imports no learner.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from soar_core.hyperparams import env_hyperparams

PAPER_DIR = Path(__file__).resolve().parent / "paper_curves"
PAPER_TABLE = PAPER_DIR / "paper_curves.parquet"
STEP_SHIFT = 5000  # the paper's step p is soar's step p + 5000
LABEL = "paper (public code, env-reward critics)"
LEGEND = "paper [env-reward critics]"  # its curves' legend prefix: soar's tag for that mode
COLUMNS = ("env", "algo", "base_algo", "soar", "critics", "clip", "experts", "seed", "step",
           "det_return")
# The paper's experts (deterministic return over 64 episodes, algorithms.md section 5), the
# normaliser of the paper's own figures when its curves are reported alone.
PAPER_EXPERT_RETURNS = {"Hopper-v5": 3500.9, "Walker2d-v5": 5580.4, "Ant-v5": 4061.4,
                        "Humanoid-v5": 5237.5, "HalfCheetah-v5": 13030.4}
# the paper's plot caps (algorithms.md section 5), on soar's step axis: soar's default budgets
PLOT_CAPS = {env: env_hyperparams(env).steps for env in PAPER_EXPERT_RETURNS}
# sigma of the paper's main figures (its README), used when ours is a preset that differs
MAIN_GRID_CLIP = {("ml-irl", "Hopper-v5"): 50, ("ml-irl", "Walker2d-v5"): 0.5,
                  ("ml-irl", "Ant-v5"): 10, ("ml-irl", "Humanoid-v5"): 5,
                  ("ml-irl", "HalfCheetah-v5"): 500, ("csil", "Hopper-v5"): 5,
                  ("csil", "Walker2d-v5"): 0.5, ("csil", "Ant-v5"): 10,
                  ("csil", "Humanoid-v5"): 0.1}


def label(which: str | Path) -> str:
    """What report.md calls the reference: the paper's runs, or the table given."""
    return LABEL if str(which) == "paper" else f"reference table {which}"


def legend_name(which: str | Path) -> str:
    """The reference curves' legend prefix (`paper [env-reward critics]: ml-irl`)."""
    return LEGEND if str(which) == "paper" else "reference"


def reference_info() -> list[dict]:
    """What `soar list --json` shows under `references`."""
    if not PAPER_TABLE.exists():
        return []
    df = pd.read_parquet(PAPER_TABLE, columns=["env", "algo"])
    return [{"name": "paper", "path": str(PAPER_TABLE), "rows": int(len(df)),
             "envs": sorted(df["env"].unique()), "algos": sorted(df["algo"].unique()),
             "source": "github stefanoviel/SOAR-IL, commit b6def1d, processed_data/",
             "licence": "MIT", "step_shift": STEP_SHIFT, "label": LABEL}]


def load_reference(which: str | Path) -> pd.DataFrame:
    """`paper` or a parquet/CSV path -> rows on soar's step axis. ValueError (one line) for a
    missing file or missing columns."""
    path = PAPER_TABLE if str(which) == "paper" else Path(which)
    if not path.is_file():
        raise ValueError(f"reference table {path} does not exist")
    try:
        df = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"reference table {path} is unreadable ({type(e).__name__})") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"reference table {path} lacks column(s) {', '.join(missing)}")
    df = df[list(COLUMNS)].copy()
    df["step"] = pd.to_numeric(df["step"], errors="coerce") + STEP_SHIFT
    df["clip"] = pd.to_numeric(df["clip"], errors="coerce")
    return df.dropna(subset=["step", "det_return"])


def matching(ref: pd.DataFrame, env: str, base: str, soar: bool, critics: float, clip: float,
             experts: float) -> pd.DataFrame:
    """The reference runs of one configuration: same env, base method, L, number of
    demonstrations and (for +soar) sigma, or the paper's main-grid sigma when none has ours."""
    rows = ref[(ref["env"] == env) & (ref["base_algo"] == base) & (ref["soar"] == soar)]
    if pd.notna(experts):
        rows = rows[rows["experts"] == experts]
    if soar:
        rows = rows[rows["critics"] == critics]
        exact = rows[np.isclose(rows["clip"], clip)] if pd.notna(clip) else rows.iloc[:0]
        main = MAIN_GRID_CLIP.get((base, env))
        rows = exact if len(exact) or main is None else rows[np.isclose(rows["clip"], main)]
    return rows


def curve(rows: pd.DataFrame) -> pd.DataFrame:
    """Per step: mean, std (ddof 1) and number of seeds of det_return."""
    g = rows.groupby("step")["det_return"]
    return pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=1), "n": g.count()}).reset_index()
