"""What a run costs before it starts: core-hours from speeds measured on this machine.

`soar run --dry-run` sums them per env and algorithm; `soar collect-experts` plans with the SAC
speeds. The machine: 2 cores of an AMD EPYC with AVX2 only (no native bf16), one torch thread per
run. A run elsewhere (a faster CPU, a GPU) takes less; the estimate says what it assumes.
"""

from __future__ import annotations

from typing import Any

# SAC training steps a second (each with its update, evaluations included) at L = 1 on one core,
# measured by the expert trainings of issue 16 on this machine
SAC_STEPS_PER_S = {"Hopper-v5": 220, "Walker2d-v5": 210, "HalfCheetah-v5": 190, "Ant-v5": 135,
                   "Humanoid-v5": 120}
DEFAULT_STEPS_PER_S = 150  # any other env (a guess, said so in the plan)
# An imitation run's step is slower than an expert's (the critics' minibatches relabelled, 10
# rollouts and 20 + 20 evaluation episodes per iteration): Hopper-v5 ML-IRL ran at 170 steps/s
# against SAC's 220 (the honest study's first iterations, nothing else running)
IMITATION_FACTOR = 170 / 220
# The share of an L = 1 step that does not grow with L: Hopper-v5 ML-IRL ran 170 steps/s at L = 1
# and 66 at L = 4, so a step costs (0.47 + 0.53 L) of an L = 1 step
FIXED_SHARE = 0.47
BC_CORE_HOURS = 10 / 60  # BC's public budget (10,000 epochs of 1000 pairs): about 10 min a core
# An update's time against the independent ensemble's at L = 4 (`bench/ensemble.py`, one run
# here: 16.0, 9.2 and 24.1 updates/s), applied to the part of a step that grows with L
ENSEMBLE_FACTOR = {"independent": 1.0, "dropout": 16.0 / 9.2, "shared": 16.0 / 24.1}


def steps_per_s(env: str, critics: int = 1, imitation: bool = True,
                ensemble: str = "independent") -> float:
    """Policy-phase steps a second of one run on one core of this machine."""
    base = SAC_STEPS_PER_S.get(env, DEFAULT_STEPS_PER_S) * (IMITATION_FACTOR if imitation else 1)
    grows = (1 - FIXED_SHARE) * critics * ENSEMBLE_FACTOR.get(ensemble, 1.0)
    return base / (FIXED_SHARE + grows)


def core_hours(cfg: Any) -> float:
    """Estimated core-hours of one resolved run (`RunConfig`) from its budget and L."""
    from soar_core.methods import parse_algo

    method = parse_algo(cfg.algo).method
    if not method.uses_sac:
        return BC_CORE_HOURS
    return cfg.steps / steps_per_s(cfg.env, cfg.sac.critics, method.imitation,
                                   cfg.sac.ensemble) / 3600


def measured(env: str) -> bool:
    """Whether env's speed was measured here (else the plan marks its estimate as a guess)."""
    return env in SAC_STEPS_PER_S
