"""`provenance.json` in every run folder: what made the run, so a curve can be trusted later.

The command line, soar's version and git commit (with a dirty flag, when run from a checkout),
the Python / torch / gymnasium / mujoco versions, host, device, threads, and the expert data the
run trained on (path, content hash, its expert and random scores, which `soar report` uses
before any other source). Each attempt (a start or a resume) is one entry of `attempts`, with
its start and end times and how it ended.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import shlex
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the module stays light: `soar --version` reads version() and git_state()
    from soar_core.config import RunConfig

PROVENANCE = "provenance.json"
COMMAND_VAR = "SOAR_COMMAND"  # set by the CLI, inherited by its job processes (local, SLURM)
ROOT = Path(__file__).resolve().parents[2]  # the checkout, when soar runs from one


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def version() -> str:
    try:
        return metadata.version("soar")
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.lru_cache(maxsize=1)
def git_state() -> dict[str, Any] | None:
    """{"commit", "dirty"} of the checkout soar runs from; None when not run from one."""
    if not (ROOT / ".git").exists():
        return None
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(status.strip())}


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("torch", "gymnasium", "mujoco", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def expert_record(cfg: RunConfig, expert_root: Path) -> dict[str, Any] | None:
    """The demonstrations a run reads: where, their hash, and their reference scores."""
    from soar_core.data.experts import dataset_dir, read_meta

    if not cfg.expert_data:
        return None
    meta = read_meta(cfg.env, expert_root) or {}
    return {"path": str((dataset_dir(cfg.env, expert_root) / "demos.npz").resolve()),
            "sha256_12": cfg.expert_data, "episodes_used": cfg.experts,
            "expert_return": meta.get("expert_return"),
            "random_return": meta.get("random_return")}


def start(run_dir: Path, cfg: RunConfig, expert_root: Path, device: str, threads: int,
          packed_with: list[int] | None = None) -> str | None:
    """Record an attempt's start (a fresh run or a resume), keeping earlier attempts. A damaged
    provenance.json is kept aside (`provenance.json.corrupt-<time>`, its earlier attempts are
    in it) and a new one started; returns the line for the run's log that says so."""
    from soar_core.data.done import read_json_object
    from soar_core.files import atomic_write_text

    path, note = run_dir / PROVENANCE, None
    old = read_json_object(path)
    if old is None and path.exists():
        aside = path.with_name(f"{PROVENANCE}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
        path.replace(aside)
        note = (f"{PROVENANCE} was unreadable; kept as {aside.name} (its earlier attempts are "
                f"there) and a new one started")
    old = old or {}
    attempts = old.get("attempts") if isinstance(old.get("attempts"), list) else []
    command = os.environ.get(COMMAND_VAR) or shlex.join(sys.argv)
    attempt: dict[str, Any] = {"started": _now(), "host": socket.gethostname(),
                               "command": command, "device": device,
                               "threads": threads, "soar": version(), "git": git_state()}
    if packed_with:
        attempt["packed_with_seeds"] = packed_with
    record = {"run_id": cfg.run_id(), "soar": version(), "git": git_state(),
              "versions": _versions(), "platform": platform.platform(),
              "expert_data": expert_record(cfg, expert_root), "attempts": [*attempts, attempt]}
    atomic_write_text(run_dir / PROVENANCE, json.dumps(record, indent=2, default=str))
    return note


def finish(run_dir: Path, state: str) -> None:
    """Close the latest attempt with its end time and outcome."""
    from soar_core.data.done import read_json_object
    from soar_core.files import atomic_write_text

    record = read_json_object(run_dir / PROVENANCE)
    if not record or not record.get("attempts") or "ended" in record["attempts"][-1]:
        return  # this attempt failed before it started training: nothing of it recorded
    if not isinstance(record["attempts"], list) or not isinstance(record["attempts"][-1], dict):
        return  # damaged since this attempt started: the next start keeps it aside
    record["attempts"][-1] |= {"ended": _now(), "state": state}
    try:
        atomic_write_text(run_dir / PROVENANCE, json.dumps(record, indent=2, default=str))
    except OSError:  # bookkeeping never fails a run whose outcome is already recorded
        pass


def recorded_expert_root(run_dir: Path) -> Path | None:
    """The expert-data folder a run trained on, as its provenance.json recorded it (None when it
    recorded none, or the file is gone): `soar eval` and `api.evaluate` read demonstrations there."""
    from soar_core.data.done import read_json_object

    record = (read_json_object(Path(run_dir) / PROVENANCE) or {}).get("expert_data")
    where = record.get("path") if isinstance(record, dict) else None
    if isinstance(where, str) and Path(where).is_file():
        return Path(where).parents[1]  # ROOT/<env>/demos.npz
    return None
