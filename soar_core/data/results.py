"""Results on disk: one folder per run holding config.json, status.json and curve.parquet.

Every file is written through a temp file and a rename, so a killed run never leaves half a
file and a reader (the progress display, `soar status`, `soar report`) never sees one.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

import pandas as pd

from soar_core.data.done import CURVE, STATUS, curve_problem, read_curve
from soar_core.files import atomic_write_parquet, atomic_write_text

LOG = "log.txt"


def write_curve(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    atomic_write_parquet(run_dir / CURVE, pd.DataFrame(rows))


def write_status(run_dir: Path, state: str, **extra: Any) -> None:
    """state: pending | running | done | failed."""
    atomic_write_text(run_dir / STATUS, json.dumps({"state": state, "time": time.time(), **extra}))


def append_log(run_dir: Path, message: str) -> None:
    """One time-stamped line in the run's log.txt (attempts, iterations, outcome, tracebacks)."""
    with open(run_dir / LOG, "a") as f:
        f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")


def curve_complete(run_dir: Path, steps: int) -> bool:
    """The curve is readable, has the required columns and its last row reaches `steps` (the
    weak check of a curve with no config; a run folder's is `done.run_curve_problem`)."""
    return curve_problem(read_curve(run_dir), steps) is None


def clean_temp_files(run_dir: Path) -> int:
    """Remove leftovers of interrupted atomic writes (`.name.XXXX.tmp`); returns how many."""
    n = 0
    for p in run_dir.glob(".*.tmp"):
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n
