"""Results on disk: one folder per run holding config.json, status.json and curve.parquet.

Every file is written through a temp file and a rename, so a killed run never leaves half a
file and a reader (the progress display, `soar status`, `soar report`) never sees one.
"""

from __future__ import annotations

import contextlib
import io
import json
import time
from pathlib import Path
from typing import Any

import pandas as pd

from soar_core.experts import atomic_write_bytes
from soar_core.lazy import torch

CURVE, CONFIG, STATUS, LOG = "curve.parquet", "config.json", "status.json", "log.txt"
REQUIRED_COLUMNS = ("env", "algo", "seed", "step", "det_return")


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, lambda f: f.write(text.encode()))


def atomic_torch_save(obj: Any, path: Path) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, lambda f: f.write(buf.getbuffer()))


def write_curve(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.BytesIO()
    pd.DataFrame(rows).to_parquet(buf, index=False)
    atomic_write_bytes(run_dir / CURVE, lambda f: f.write(buf.getbuffer()))


def read_curve(run_dir: Path) -> pd.DataFrame | None:
    p = run_dir / CURVE
    try:
        return pd.read_parquet(p) if p.exists() else None
    except Exception:
        return None


def write_status(run_dir: Path, state: str, **extra: Any) -> None:
    """state: pending | running | done | failed."""
    atomic_write_text(run_dir / STATUS, json.dumps({"state": state, "time": time.time(), **extra}))


def append_log(run_dir: Path, message: str) -> None:
    """One time-stamped line in the run's log.txt (attempts, iterations, outcome, tracebacks)."""
    with open(run_dir / LOG, "a") as f:
        f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")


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


def curve_complete(run_dir: Path, steps: int) -> bool:
    """The curve is readable, has the required columns and its last row reaches `steps`."""
    df = read_curve(run_dir)
    if df is None or df.empty or not set(REQUIRED_COLUMNS) <= set(df.columns):
        return False
    last = pd.to_numeric(df["step"], errors="coerce").max()
    return bool(last == last and int(last) >= steps)


def clean_temp_files(run_dir: Path) -> int:
    """Remove leftovers of interrupted atomic writes (`.name.XXXX.tmp`); returns how many."""
    n = 0
    for p in run_dir.glob(".*.tmp"):
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n
