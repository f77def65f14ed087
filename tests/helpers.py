"""Small configurations so that real training code runs in seconds."""

from __future__ import annotations

from soar_core.config import RunConfig
from soar_core.runs.resolve import resolve


def tiny(algo: str = "ml-irl", seed: int = 0, steps: int = 400, env: str = "Pendulum-v1",
         **loop) -> RunConfig:
    cfg = resolve(algo, env, seed, steps)
    settings = dict(iteration_steps=200, start_steps=100, update_after=100, rollouts=2,
                    eval_episodes=2, horizon=50, checkpoint_every=1)
    settings.update(loop)
    for k, v in settings.items():
        setattr(cfg.loop, k, v)
    cfg.sac.hidden = (32, 32)
    cfg.sac.batch_size = 16
    return cfg
