"""What a run costs before it starts: core-hours from speeds measured on this machine.

`soar run --dry-run` sums them per env and algorithm; `soar collect-experts` plans with the SAC
speeds. The machine: 2 cores of an AMD EPYC with AVX2 only (no native bf16), one torch thread per
run. An iteration costs its policy-phase steps (each with an update, slower with L) plus its
episodes (the cost update's rollouts and the 2 x eval_episodes evaluations), taken at full length
T: an imitation learner soon survives whole episodes, so this is the cost of most of a run (an
upper bound early on, when episodes end in falls). A run elsewhere (a faster CPU, a GPU) takes
less; the estimate says what it assumes.
"""

from __future__ import annotations

from typing import Any

# SAC training steps a second (each with its update) at L = 1 on one core, measured by the expert
# trainings of issue 16 on this machine (their few evaluation episodes included)
SAC_STEPS_PER_S = {"Hopper-v5": 220, "Walker2d-v5": 210, "HalfCheetah-v5": 190, "Ant-v5": 135,
                   "Humanoid-v5": 120}
DEFAULT_STEPS_PER_S = 150  # any other env (a guess, said so in the plan)
# The share of an update step that does not grow with L: Hopper-v5 ML-IRL ran 170 steps/s at L = 1
# and 66 at L = 4 (short episodes, the honest study's first iterations), so a step costs
# (0.47 + 0.53 L) of an L = 1 step
FIXED_SHARE = 0.47
# Seconds per episode step (env step and the batched policy call): Hopper-v5 ML-IRL iterations
# grew from 30 s to 63-80 s at L = 1 once its 10 rollouts and 40 evaluation episodes ran their
# 1000 steps (the honest study, two runs on two cores)
EPISODE_STEP_S = 1.0e-3
BC_CORE_HOURS = 10 / 60  # BC's public budget (10,000 epochs of 1000 pairs): about 10 min a core
# An update's time against the independent ensemble's at L = 4 (`bench/ensemble.py`, one run
# here, 2026-12-20: 33.6, 28.9 and 60.0 updates/s), applied to the part of a step that grows with L
ENSEMBLE_FACTOR = {"independent": 1.0, "dropout": 33.6 / 28.9, "shared": 33.6 / 60.0}


def steps_per_s(env: str, critics: int = 1, ensemble: str = "independent") -> float:
    """Policy-phase steps a second (each with its update, no episodes) of one run on one core."""
    grows = (1 - FIXED_SHARE) * critics * ENSEMBLE_FACTOR.get(ensemble, 1.0)
    return SAC_STEPS_PER_S.get(env, DEFAULT_STEPS_PER_S) / (FIXED_SHARE + grows)


def iteration_seconds(cfg: Any, steps: int) -> float:
    """One iteration of `steps` policy-phase steps, its episodes at full length."""
    from soar_core.methods import parse_algo

    method = parse_algo(cfg.algo).method
    episodes = 2 * cfg.loop.eval_episodes + (cfg.loop.rollouts if method.needs_rollouts else 0)
    update = steps / steps_per_s(cfg.env, cfg.sac.critics, cfg.sac.ensemble)
    return update + episodes * cfg.loop.horizon * EPISODE_STEP_S


def core_hours(cfg: Any) -> float:
    """Estimated core-hours of one resolved run (`RunConfig`)."""
    from soar_core.methods import parse_algo

    if not parse_algo(cfg.algo).method.uses_sac:
        return BC_CORE_HOURS
    return sum(iteration_seconds(cfg, cfg.iteration_steps_at(it))
               for it in range(cfg.iterations)) / 3600


def measured(env: str) -> bool:
    """Whether env's speed was measured here (else the plan marks its estimate as a guess)."""
    return env in SAC_STEPS_PER_S
