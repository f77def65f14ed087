"""From a grid point (algo, env, seed, ...) to a resolved `RunConfig`: the dataclass defaults,
the env's table, the method's table, then the explicit values; and the checks made before any
run starts (a misspelt table key, missing or changed demonstrations)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from soar_core.config import CRITIC_REWARDS, LoopConfig, RunConfig, SACConfig
from soar_core.data.envs import env_info
from soar_core.data.experts import DEFAULT_ROOT, dataset_dir, fingerprint, load_expert
from soar_core.errors import SoarError, UsageError, did_you_mean
from soar_core.hyperparams import EnvHyperparams, env_hyperparams
from soar_core.learn.sac import ENSEMBLES, PRECISIONS
from soar_core.methods import SOAR_CRITICS, parse_algo

MAX_CRITICS = 64  # 2L critic networks and 2L targets: beyond this a typo, not an ensemble


def resolve(algo: str, env: str, seed: int, steps: int | None = None, experts: int = 16,
            critics: int | None = None, sigma: float | None = None,
            device: str = "auto", expert_root: Path = DEFAULT_ROOT,
            critic_reward: str = "learned", precision: str = "fp32",
            ensemble: str = "independent") -> RunConfig:
    """The defaults, the env's table (`soar_core.hyperparams`), the method's table, then the
    explicit grid values on top.

    Without `critics`/`sigma`, a +soar method uses L = 4 and its per-env sigma; a base method is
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
    if precision not in PRECISIONS:
        raise UsageError(f"--precision must be one of {', '.join(PRECISIONS)}, got '{precision}'")
    if ensemble not in ENSEMBLES:
        raise UsageError(f"--ensemble must be one of {', '.join(ENSEMBLES)}, got '{ensemble}'")
    if ensemble != "independent" and precision != "fp32":
        raise UsageError(f"--ensemble {ensemble} runs in fp32 only (bf16 is the hand-written path's)")
    info = env_info(env)
    table = env_hyperparams(env)
    check_preset(env, table)
    loop = LoopConfig(**{"horizon": info.horizon, **table.loop})
    method_cfg = a.method.method_defaults(env)
    sac = SACConfig(**{**table.sac, **a.method.sac_overrides}, precision=precision,
                    ensemble=ensemble)
    if a.soar:
        sac.critics = SOAR_CRITICS if critics is None else critics
        sac.sigma = a.method.sigma_for(env) if sigma is None else sigma
    for name, value in (("steps", steps), ("experts", experts), ("critics", sac.critics)):
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be positive, got {value}")
    if not math.isfinite(sac.sigma) or sac.sigma < 0:
        raise UsageError(f"--clip must be a finite number >= 0, got {sac.sigma}")
    if sac.critics > MAX_CRITICS:
        raise UsageError(f"--critics must be at most {MAX_CRITICS}, got {sac.critics}")
    return RunConfig(env=env, algo=a.name, base_algo=a.method.name, soar=a.soar, seed=seed,
                     steps=steps or table.steps, experts=experts,
                     expert_data=fingerprint(env, expert_root) if a.method.needs_expert else "",
                     critic_reward=critic_reward,
                     sac=sac, loop=loop, method=method_cfg, device=device)


def check_preset(env: str, table: EnvHyperparams) -> None:
    """Every key of an env's table names a field: of LoopConfig / SACConfig, or of at least one
    method's Config. A misspelt key is an error naming the nearest valid one, never dropped."""
    from soar_core.methods import METHODS

    valid = {"loop": {f.name for f in dataclasses.fields(LoopConfig)},
             "sac": {f.name for f in dataclasses.fields(SACConfig)},
             "method": {f.name for m in METHODS.values() for f in dataclasses.fields(m.Config)}}
    for section in valid:
        values = getattr(table, section)
        for key in values:
            if key not in valid[section]:
                raise SoarError(f"hyperparameters of {env}: unknown key {section}.{key}"
                                f"{did_you_mean(key, sorted(valid[section]))}")


def check_expert(cfg: RunConfig, expert_root: Path = DEFAULT_ROOT) -> bool:
    """Fail before launching anything if the run's expert data is missing or unusable.
    Returns whether the run reads expert data at all."""
    if not parse_algo(cfg.algo).method.needs_expert:
        return False
    info = env_info(cfg.env)
    load_expert(cfg.env, expert_root, info.obs_dim, info.act_dim).first(cfg.experts)
    return True


def verify_expert_data(cfg: RunConfig, expert_root: Path) -> None:
    """The demonstrations on disk are the ones the run id names (their content hash), or the run
    is refused: data re-collected while a sweep was queued must never train under the old id."""
    if not cfg.expert_data:
        return
    now = fingerprint(cfg.env, expert_root)
    if now != cfg.expert_data:
        where = dataset_dir(cfg.env, expert_root) / "demos.npz"
        what = f"now {now}" if now else "now missing"
        raise SoarError(f"the expert data {where} changed since this run was planned (hash "
                        f"{cfg.expert_data} in its config, {what}); re-run `soar run` to plan runs "
                        f"on the data there now")
