"""Results on disk: one folder per run holding config.json, status.json and curve.parquet.

Every file is written through a temp file and a rename, so a killed run never leaves half a
file and a reader (the progress display, `soar status`, `soar report`) never sees one.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from soar_core.experts import atomic_write_bytes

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


def read_status(run_dir: Path) -> dict[str, Any]:
    p = run_dir / STATUS
    try:
        return json.loads(p.read_text()) if p.exists() else {"state": "pending"}
    except (json.JSONDecodeError, OSError):
        return {"state": "unknown"}
