"""Where soar finds its expert data, whatever the current folder (no heavy imports here: the
CLI reads it to answer `--help` fast).

Order: an explicit `--expert-dir`, then `$SOAR_EXPERT_DIR`, then the `expert_data/` shipped
with the checkout soar is installed from, then `./expert_data`.
"""

from __future__ import annotations

import os
from pathlib import Path

EXPERT_DIR_VAR = "SOAR_EXPERT_DIR"
SHIPPED = Path(__file__).resolve().parents[2] / "expert_data"


def default_expert_root() -> Path:
    if os.environ.get(EXPERT_DIR_VAR):
        return Path(os.environ[EXPERT_DIR_VAR])
    return SHIPPED if SHIPPED.is_dir() else Path("expert_data")
