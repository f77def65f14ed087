"""From a grid point (algo, env, seed, ...) to a resolved `RunConfig`, and running one to disk."""

from __future__ import annotations

import dataclasses
import json
import time
import traceback
from pathlib import Path
from typing import Any

from soar_core.config import CRITIC_REWARDS, LoopConfig, RunConfig, env_preset
from soar_core.envs import env_info
from soar_core.errors import SoarError, UsageError
from soar_core.experts import DEFAULT_ROOT, fingerprint, load_expert
from soar_core.loop import Trainer
from soar_core.methods import SOAR_CRITICS, parse_algo
from soar_core.results import CONFIG, LOG, atomic_write_text, read_status, write_status
from soar_core.sac import SACConfig


def resolve(algo: str, env: str, seed: int, steps: int | None = None, experts: int = 16,
            critics: int | None = None, clip: float | None = None,
            device: str = "auto", expert_root: Path = DEFAULT_ROOT,
            critic_reward: str = "learned") -> RunConfig:
    """Presets of the env and the method, then the explicit grid values on top.

    Without `critics`/`clip`, a +soar method uses L = 4 and its per-env sigma; a base method is
    always L = 1 (the grid axes only multiply +soar methods). `critic_reward="env"` is the
    paper-code mode (critics on the stored env reward) where the method has one.
    """
    a = parse_algo(algo)
    if critic_reward not in CRITIC_REWARDS:
        raise UsageError(f"--critic-reward must be one of {', '.join(CRITIC_REWARDS)}, "
                         f"got '{critic_reward}'")
    if critic_reward == "env" and not a.method.env_critics_apply:
        raise UsageError(f"--critic-reward env does not apply to {a.name}: "
                         f"{a.method.env_critics_refusal}")
    if not a.method.imitation:  # RL on the true reward (expert training)
        critic_reward = "env"
    info = env_info(env)
    preset = env_preset(env)
    loop = LoopConfig(**{"horizon": info.horizon, **preset.get("loop", {})})
    method_fields = {f.name for f in dataclasses.fields(a.method.Config)}
    method_cfg = {k: v for k, v in preset.get("method", {}).items() if k in method_fields}
    method_cfg = dataclasses.asdict(a.method.Config(**method_cfg))
    sac = SACConfig(**{**preset.get("sac", {}), **a.method.sac_overrides})
    if a.soar:
        sac.critics = SOAR_CRITICS if critics is None else critics
        sac.clip = a.method.clip_for(env) if clip is None else clip
    for name, value in (("steps", steps), ("experts", experts), ("critics", sac.critics)):
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be positive, got {value}")
    if sac.clip < 0:
        raise UsageError(f"--clip must be >= 0, got {sac.clip}")
    return RunConfig(env=env, algo=a.name, base_algo=a.method.name, soar=a.soar, seed=seed,
                     steps=steps or info.default_steps, experts=experts,
                     expert_data=fingerprint(env, expert_root) if a.method.needs_expert else "",
                     critic_reward=critic_reward,
                     sac=sac, loop=loop, method=method_cfg, device=device)


def check_expert(cfg: RunConfig, expert_root: Path = DEFAULT_ROOT) -> bool:
    """Fail before launching anything if the run's expert data is missing or unusable.
    Returns whether the run reads expert data at all."""
    if not parse_algo(cfg.algo).method.needs_expert:
        return False
    info = env_info(cfg.env)
    load_expert(cfg.env, expert_root, info.obs_dim, info.act_dim).first(cfg.experts)
    return True


def is_done(run_dir: Path) -> bool:
    return read_status(run_dir).get("state") == "done"


def log_event(run_dir: Path, message: str) -> None:
    """One time-stamped line in the run's log.txt (attempts, resumes, outcome, tracebacks)."""
    with open(run_dir / LOG, "a") as f:
        f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")


def execute(cfg_dict: dict[str, Any], run_dir: str, expert_root: str = str(DEFAULT_ROOT),
            info: dict[str, Any] | None = None) -> str:
    """Run one configuration into run_dir (resuming a checkpoint there). Picklable for workers.

    Returns the final state; failures are recorded in status.json and log.txt, not raised, so
    one failing run never stops a sweep. `info` (host, pid, job id...) is kept in status.json;
    log.txt gets a line per attempt saying whether it started fresh or resumed, and where.
    """
    cfg = RunConfig.from_dict(cfg_dict)
    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    info = {"started": time.time(), **(info or {})}
    where = " ".join(f"{k}={info[k]}" for k in ("host", "pid", "job") if info.get(k) is not None)
    where = f" ({where})" if where else ""
    atomic_write_text(d / CONFIG, json.dumps(cfg.to_dict(), indent=2, default=str))
    write_status(d, "running", **info)
    try:
        trainer = Trainer(cfg, d, Path(expert_root))
        if trainer.rows:  # a checkpoint was found: the curve goes on from its last row
            info["resumed_from"] = len(trainer.rows)
            write_status(d, "running", **info)
            log_event(d, f"resumed from checkpoint at iteration {len(trainer.rows)}"
                         f"/{cfg.iterations}{where}")
        else:
            log_event(d, f"started: {cfg.iterations} iterations{where}")
        df = trainer.run()
    except Exception as e:  # recorded for the outcome table; the sweep goes on
        log_event(d, "failed:\n" + traceback.format_exc())
        msg = str(e) if isinstance(e, SoarError) else f"{type(e).__name__}: {e}"
        write_status(d, "failed", error=msg.splitlines()[0] if msg else type(e).__name__,
                     log=str(d / LOG), **info)
        return "failed"
    final = float(df["det_return"].iloc[-1])
    write_status(d, "done", final_det_return=final, rows=len(df), finished=time.time(), **info)
    log_event(d, f"done: {len(df)} iterations, final det return {final:.1f}")
    return "done"
