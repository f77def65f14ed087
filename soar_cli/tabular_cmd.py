"""`soar run --envs tabular-hard --algos tabular,tabular+soar`: the paper's exploration study.

The tabular algorithm is vectorised over seeds, so one run folder holds all seeds of one
(L, optimism rule) pair; its files are the same as a deep run's (config.json, status.json,
curve.parquet), so `soar report` and `soar status` read it the same way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from rich.console import Console
from rich.table import Table

from soar_core.config import SCHEMA_VERSION
from soar_core.data.done import CONFIG, read_status
from soar_core.data.results import write_curve, write_status
from soar_core.errors import UsageError
from soar_core.files import atomic_write_text
from soar_core.tabular import ENV_ID, TabularConfig, run_tabular, summarise_tabular

TABULAR_ALGOS = ("tabular", "tabular+soar")
DEFAULT_SOAR_CRITICS = 3  # the smallest L that reaches the expert on every seed in the paper


def critic_values(algos: list[str], critics: list[int] | None) -> list[int]:
    """`tabular` is L = 1; `tabular+soar` takes the L > 1 values of --critics (default 3)."""
    bad = [a for a in algos if a not in TABULAR_ALGOS]
    if bad:
        raise UsageError(f"'{bad[0]}' does not run on {ENV_ID}; use {' or '.join(TABULAR_ALGOS)}")
    values: list[int] = []
    if "tabular" in algos:
        values.append(1)
    if "tabular+soar" in algos:
        values += [L for L in (critics or [DEFAULT_SOAR_CRITICS]) if L > 1]
    return sorted(set(values))


def run_tabular_sweep(algos: list[str], critics: list[int] | None, seeds: list[int],
                      cfg: TabularConfig, out: Path, force: bool, dry_run: bool,
                      console: Console) -> None:
    Ls = critic_values(algos, critics)
    if not Ls:
        raise UsageError("tabular+soar needs --critics values above 1")
    planned = []
    for L in Ls:
        config = {"env": ENV_ID, "algo": "tabular" if L == 1 else "tabular+soar", "critics": L,
                  "seeds": seeds, "tabular": dataclasses.asdict(cfg), "schema": SCHEMA_VERSION}
        run_id = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:12]
        name = f"{ENV_ID}__{config['algo']}__L{L}__{cfg.optimism}__{cfg.trajectory}__{run_id}"
        planned.append((config, out / name))
    if dry_run:
        for config, d in planned:
            console.print(f"{d.name}: L={config['critics']}, {len(seeds)} seeds, K={cfg.iterations}, "
                          f"{cfg.trajectory} trajectories")
        console.print(f"{len(planned)} jobs")
        return
    frames = []
    for config, d in planned:
        if read_status(d).get("state") == "done" and not force:
            console.print(f"skipping finished {d.name}")
            frames.append(None)
            continue
        df = run_tabular(cfg, config["critics"], seeds)
        df["run_id"] = d.name.rsplit("__", 1)[-1]
        d.mkdir(parents=True, exist_ok=True)
        atomic_write_text(d / CONFIG, json.dumps(config, indent=2))
        write_curve(d, df.to_dict("records"))
        write_status(d, "done", rows=len(df))
        frames.append(df)
    done = [f for f in frames if f is not None]
    if done:
        import pandas as pd

        summary = summarise_tabular(pd.concat(done))
        t = Table(title=f"{ENV_ID}: final value (expert {done[0]['expert_return'].iloc[0]:.2f})")
        for col in ("trajectory", "optimism", "L", "seeds", "final value", "stuck < 99%",
                    "first k >= 99%"):
            t.add_column(col)
        for r in summary.itertuples():
            first = "never" if r.first_k is None or r.first_k != r.first_k else str(int(r.first_k))
            t.add_row(r.trajectory, r.optimism, str(r.critics), str(r.seeds),
                      f"{r.final_mean:.2f} +- {r.final_std:.2f}", str(r.stuck), first)
        console.print(t)
