"""The registry: a name such as `rkl+soar` -> a method class plus the SOAR switch."""

from __future__ import annotations

from dataclasses import dataclass

from soar_core.errors import UsageError, did_you_mean
from soar_core.methods.base import Method
from soar_core.methods.bc import BC
from soar_core.methods.csil import CSIL
from soar_core.methods.gail import GAIL
from soar_core.methods.ml_irl import MLIRL, MLIRLSA
from soar_core.methods.opt_ail import OptAIL, OptAILSA
from soar_core.methods.rkl import RKL
from soar_core.methods.sac_rl import TrueRewardSAC
from soar_core.methods.sqil import SQIL

METHODS: dict[str, type[Method]] = {
    m.name: m
    for m in (MLIRL, MLIRLSA, RKL, CSIL, GAIL, SQIL, OptAIL, OptAILSA, BC, TrueRewardSAC)
}
ALIASES = {"maxentirl": "ml-irl", "maxentirl_sa": "ml-irl-sa", "cisl": "csil", "f-irl": "rkl",
           "firl": "rkl", "opt_ail": "opt-ail", "opt_ail_sa": "opt-ail-sa"}
SOAR_SUFFIX = "+soar"
SOAR_CRITICS = 4  # L of every published +soar run


@dataclass(frozen=True)
class Algo:
    method: type[Method]
    soar: bool

    @property
    def name(self) -> str:
        return self.method.name + (SOAR_SUFFIX if self.soar else "")


def parse_algo(name: str) -> Algo:
    """`ml-irl+soar` -> Algo(MLIRL, soar=True); aliases of the public code are accepted."""
    raw = name.strip()
    base, soar = (raw[: -len(SOAR_SUFFIX)], True) if raw.endswith(SOAR_SUFFIX) else (raw, False)
    base = ALIASES.get(base, base)
    if base not in METHODS:
        known = ", ".join(algorithm_names())
        hint = did_you_mean(raw, algorithm_names() + list(ALIASES))
        raise UsageError(f"unknown algorithm '{raw}'{hint} (known: {known})")
    method = METHODS[base]
    if soar and not method.soar_applies:
        reason = method.soar_refusal or "it trains no SAC critics to ensemble"
        raise UsageError(f"'{raw}': +soar does not apply to {base}: {reason}")
    return Algo(method, soar)


def algorithm_names() -> list[str]:
    names = []
    for name, m in METHODS.items():
        names.append(name)
        if m.soar_applies:
            names.append(name + SOAR_SUFFIX)
    return names
