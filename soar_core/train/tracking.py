"""Where a run's rows go besides its curve: TensorBoard (`--tensorboard`) and Weights & Biases
(`--wandb`, CleanRL's `--track`), one writer each with `log(row)` and `finish()`; the loop makes
them on the first row and drops one that fails (`Trainer.bookkeeping`).

W&B: one W&B run per soar run.

The curve (`curve.parquet`) stays the source of truth; W&B gets the same scalars as
`--tensorboard` at each row's policy-phase step, the resolved config and the provenance. The W&B
run id is the soar run id (a resumed run continues its W&B run), its name the run folder's, its
group the configuration (`configuration_id`: the run id less the seed), so W&B's grouped plots
are soar's seed means. `WANDB_MODE=offline` works with no network (the run is written under
RUN/wandb/, `wandb sync` uploads it later; `read_offline_run` reads it back). Optional extra:
`pip install 'soar[wandb]'`. Like every bookkeeping writer it never fails training: the loop
logs one warning and goes on.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
from pathlib import Path
from typing import Any

from soar_core.config import RunConfig

SKIPPED = ("iteration", "step", "seed", "critics", "experts", "clip")  # not scalars of interest


def configuration_id(cfg: RunConfig) -> str:
    """The run id less the seed: the same for every seed of one configuration."""
    return dataclasses.replace(cfg, seed=0).run_id()


def scalars(row: dict[str, Any]) -> dict[str, float]:
    """A curve row's numeric values (what `--tensorboard` writes too)."""
    return {k: v for k, v in row.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in SKIPPED}


class TensorBoardRun:
    """RUN/tensorboard/: the row's scalars at its policy-phase step (rows redone after a resume
    are written again at the same steps)."""

    def __init__(self, cfg: RunConfig, run_dir: Path):
        from torch.utils.tensorboard import SummaryWriter  # soar[tensorboard]

        folder = run_dir / "tensorboard"
        folder.mkdir(exist_ok=True)
        if not os.access(folder, os.W_OK):  # its writer thread would die on it later
            raise PermissionError(f"{folder} is not writable")
        self.writer = SummaryWriter(str(folder))

    def log(self, row: dict[str, Any]) -> None:
        for k, v in scalars(row).items():
            self.writer.add_scalar(k, v, row["step"])
        self.writer.flush()

    def finish(self) -> None:
        self.writer.close()


class WandbRun:
    """The W&B run of one soar run, made on its first row."""

    def __init__(self, cfg: RunConfig, run_dir: Path):
        import wandb  # soar[wandb]

        record: dict[str, Any] = {}
        with_provenance = run_dir / "provenance.json"
        if with_provenance.exists():
            try:
                record = json.loads(with_provenance.read_text())
            except (OSError, ValueError):
                record = {}
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", "soar"), id=cfg.run_id(), resume="allow",
            name=cfg.dirname(), group=f"{cfg.env}__{cfg.algo}__{configuration_id(cfg)}",
            job_type=cfg.critic_reward + "-reward critics",
            tags=[cfg.env, cfg.algo, f"critics:{cfg.critic_reward}"],
            config={**cfg.to_dict(), "run_id": cfg.run_id(), "provenance": record},
            dir=str(run_dir), reinit="create_new", settings=wandb.Settings(silent=True))

    def log(self, row: dict[str, Any]) -> None:
        self.run.log(scalars(row), step=int(row["step"]))

    def finish(self) -> None:
        self.run.finish()


def read_offline_run(run_dir: Path) -> dict[str, Any]:
    """An offline W&B run written under RUN/wandb/ read back: its id, group, config and history
    rows (each a dict of the logged values), from the `.wandb` file (a LevelDB-style log of
    protobuf records: 32 KiB blocks, 7-byte record headers, after a 7-byte file header)."""
    from wandb.proto import wandb_internal_pb2 as pb

    (path,) = sorted(Path(run_dir).glob("wandb/offline-run-*/run-*.wandb"))[-1:]
    data, block, pos = path.read_bytes(), 32768, 7
    records, part = [], b""
    while pos + 7 <= len(data):
        left = block - pos % block
        _crc, n, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if left < 7 or (n == 0 and kind == 0):  # a block's padding
            pos += left
            continue
        part += data[pos + 7:pos + 7 + n]
        pos += 7 + n
        if kind in (1, 4):  # a FULL record, or the LAST piece of one
            records.append(part)
            part = b""
    out: dict[str, Any] = {"config": {}, "history": []}
    for raw in records:
        r = pb.Record()
        r.ParseFromString(raw)
        kind = r.WhichOneof("record_type")
        if kind == "run":
            out |= {"id": r.run.run_id, "group": r.run.run_group, "name": r.run.display_name}
            out["config"] |= {i.key: json.loads(i.value_json) for i in r.run.config.update}
        elif kind == "config":
            out["config"] |= {i.key: json.loads(i.value_json) for i in r.config.update}
        elif kind == "history":
            out["history"].append({i.key or "/".join(i.nested_key): json.loads(i.value_json)
                                   for i in r.history.item})
    return out
