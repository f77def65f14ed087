"""Give the study's runs made at commit 11d3299 the run ids of today's code (one-off, idempotent).

Two bookkeeping changes since 11d3299 renamed every run without changing what it computes: run
ids no longer hash `loop.checkpoint_every` (when state is saved), and `sac.precision` joined the
config (fp32, what every run used). This rewrites config.json with today's resolved fields, sets
the rows' `run_id` (and adds `precision`), and renames the folder, so that `soar run` resumes the
study and skips what is done instead of starting it again.

    python docs/reference-study/rename_to_current_ids.py docs/reference-study/runs
"""

import json
import sys
from pathlib import Path

import pandas as pd

from soar_core.config import RunConfig
from soar_core.files import atomic_write_text

for folder in sorted(Path(sys.argv[1]).iterdir()):
    cfg = RunConfig.from_dict(json.loads((folder / "config.json").read_text()))
    new = folder.with_name(cfg.dirname())
    if new == folder:
        continue
    atomic_write_text(folder / "config.json", json.dumps(cfg.to_dict(), indent=2, default=str))
    curve = pd.read_parquet(folder / "curve.parquet")
    curve["run_id"] = cfg.run_id()
    if "precision" not in curve:
        curve.insert(curve.columns.get_loc("run_id"), "precision", cfg.sac.precision)
    curve.to_parquet(folder / "curve.parquet", index=False)
    folder.rename(new)
    print(f"{folder.name} -> {new.name}")
