"""`--set KEY=V1,V2,...`: any hyperparameter of a resolved run, by its dotted name, as a grid axis.

Keys name a field of the run's configuration: `sac.<field>` (SACConfig), `loop.<field>`
(LoopConfig) or `method.<field>` (the method's own Config, e.g. `method.reward_lr`). Values are
converted to the field's type (a tuple of ints is written `64-64`); an unknown key is an error
that names the nearest valid one, and so is a key the chosen method does not have. Four fields
have their own options (`--critics`, `--clip`, `--precision`, `--ensemble`) and are refused
here, so that a grid has one spelling for them.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
from collections.abc import Callable, Iterable
from typing import Any

from soar_core.config import RENAMED, LoopConfig, RunConfig, SACConfig
from soar_core.errors import UsageError, did_you_mean
from soar_core.methods import parse_algo

OWN_OPTIONS = {"sac.critics": "--critics", "sac.sigma": "--clip", "sac.precision": "--precision",
               "sac.ensemble": "--ensemble"}
AT_LEAST_ONE = {"sac.batch_size", "sac.buffer_size", "loop.iteration_steps", "loop.rollouts",
                "loop.eval_episodes", "loop.horizon", "loop.checkpoint_every",
                "method.reward_steps", "method.bc_epochs", "method.bc_batch"}
UNIT_INTERVAL = {"sac.gamma", "sac.polyak"}
# Upper bounds: beyond them a value is a typo, not a plan (a buffer of 1e300 transitions would
# pass a dry run and fail at its first allocation). Integers not named here: at most MAX_INT.
MAX_INT = 10**9
UPPER = {"sac.batch_size": 100_000, "sac.buffer_size": 100_000_000, "loop.rollouts": 10_000,
         "loop.eval_episodes": 10_000, "loop.horizon": 1_000_000, "method.bc_batch": 1_000_000,
         "method.reward_steps": 100_000}
MAX_WIDTH, MAX_DEPTH = 65_536, 64  # hidden-layer sizes (`--set sac.hidden=256-256`)

# Keys that change nothing for some runs: a `--set` of one would be a new run id computing the
# same run (duplicate compute), so it is refused like an unknown key. Each rule takes the run's
# resolved configuration and says why `key` is inert there (None: it matters); `*` matches any
# field. A hyperparameter that acts only under some setting adds its rule here.
Rule = Callable[[RunConfig], "str | None"]
INERT: list[tuple[str, Rule]] = [
    ("sac.*", lambda c: None if parse_algo(c.algo).method.uses_sac
     else f"{c.algo} trains no SAC"),
    ("sac.kappa", lambda c: "it weighs the ensemble std, and with L = 1 there is none"
     if c.sac.critics == 1 else None),
    ("sac.kappa", lambda c: "with sigma = 0 the std term is clipped to 0"
     if c.sac.sigma <= 0 else None),
    ("sac.dropout", lambda c: None if c.sac.ensemble == "dropout"
     else f"only the dropout ensemble has dropout (this run's is {c.sac.ensemble})"),
    ("method.reward_center", lambda c: "its critics train on the env reward, not on r"
     if c.critic_reward == "env" else None),
]


def inert_reason(key: str, cfg: RunConfig) -> str | None:
    """Why `key` changes nothing in a run of `cfg` (None: it matters), by the INERT rules."""
    for pattern, rule in INERT:
        if fnmatch.fnmatchcase(key, pattern) and (why := rule(cfg)):
            return why
    return None


def check_inert(cfg: RunConfig, keys: Iterable[str]) -> None:
    """Refuse `--set` keys that change nothing in this run (exit 2), before anything runs."""
    for key in keys:
        why = inert_reason(key, cfg)
        if why:
            raise UsageError(f"--set {key} changes nothing for {cfg.algo} on {cfg.env} ({why}); "
                             f"it would only be a new run id for the same run")


def fields_of(algo: str) -> dict[str, dataclasses.Field]:
    """Every settable key of `algo`'s runs -> its dataclass field."""
    out = {f"sac.{f.name}": f for f in dataclasses.fields(SACConfig)}
    out |= {f"loop.{f.name}": f for f in dataclasses.fields(LoopConfig)}
    out |= {f"method.{f.name}": f for f in dataclasses.fields(parse_algo(algo).method.Config)}
    return {k: v for k, v in out.items() if k not in OWN_OPTIONS}


def parse_set(items: list[str] | None) -> list[tuple[str, list[str]]]:
    """`["sac.kappa=0.5,1,2", ...]` -> [("sac.kappa", ["0.5", "1", "2"]), ...] (syntax only)."""
    out: list[tuple[str, list[str]]] = []
    for item in items or []:
        key, sep, values = item.partition("=")
        key = key.strip()
        raw = [v.strip() for v in values.split(",")]
        if not sep or not key or not all(raw):
            raise UsageError(f"--set expects KEY=V1,V2,... (e.g. sac.kappa=0.5,1,2), got '{item}'")
        if key in OWN_OPTIONS:
            raise UsageError(f"--set {key}: use {OWN_OPTIONS[key]} for it")
        renamed = {old: new for new, old in RENAMED.items()}
        if key in renamed:
            raise UsageError(f"--set {key}: renamed {renamed[key]}"
                             + (f" (use {OWN_OPTIONS[renamed[key]]})"
                                if renamed[key] in OWN_OPTIONS else ""))
        if key in {k for k, _ in out}:
            raise UsageError(f"--set {key} given twice: put all its values in one list")
        out.append((key, raw))
    return out


def check_keys(sets: list[tuple[str, list[str]]], algos: list[str]) -> None:
    """Every key exists for every chosen method, and every value converts: fail before any run."""
    for algo in algos:
        valid = fields_of(algo)
        for key, values in sets:
            if key not in valid:
                if key.startswith("method.") and any(key in fields_of(a) for a in algos):
                    raise UsageError(f"--set {key}: {parse_algo(algo).name} has no such "
                                     f"hyperparameter (it would be ignored)")
                raise UsageError(f"--set: unknown key '{key}'{did_you_mean(key, list(valid))} "
                                 f"(keys: sac.*, loop.*, method.*; `soar show RUN_DIR` lists a "
                                 f"run's)")
            for v in values:
                convert(key, valid[key], v)
            if key == "loop.absorbing" and not parse_algo(algo).method.absorbing_applies:
                raise UsageError(f"--set loop.absorbing does not apply to {parse_algo(algo).name}:"
                                 f" it has no learned reward to score the absorbing state")


def as_set_value(value: Any) -> str:
    """A Python value as `--set` writes it (what `convert` reads back): tuples as 64-64, floats
    exactly (repr), anything else as str. `soar tune` and `soar_core.api` pass values this way."""
    if isinstance(value, (tuple, list)):
        return "-".join(str(int(v)) for v in value)
    return repr(value) if isinstance(value, float) else str(value)


def convert(key: str, f: dataclasses.Field, raw: str) -> Any:
    """`raw` as the field's type, with range checks that catch typos."""
    kind = str(f.type)
    try:
        if kind.startswith("tuple"):
            value: Any = tuple(int(x) for x in raw.replace("x", "-").split("-"))
            if not value or min(value) < 1:
                raise ValueError
        elif kind == "bool":
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            value = raw.lower() in ("true", "1", "yes")
        elif kind == "int":
            number = float(raw)
            if not number.is_integer():
                raise ValueError
            value = int(number)
        elif kind == "float":
            value = float(raw)
            if not math.isfinite(value):
                raise ValueError
        else:
            value = raw
    except ValueError:
        want = {"int": "an integer", "float": "a finite number", "bool": "true or false"}.get(
            kind, "sizes like 64-64" if kind.startswith("tuple") else kind)
        raise UsageError(f"--set {key}={raw}: expected {want}") from None
    high = UPPER.get(key, MAX_INT)
    if isinstance(value, int) and not isinstance(value, bool) and value > high:
        raise UsageError(f"--set {key}={raw}: must be at most {high:,}")
    if isinstance(value, tuple) and (max(value) > MAX_WIDTH or len(value) > MAX_DEPTH):
        raise UsageError(f"--set {key}={raw}: at most {MAX_DEPTH} layers of at most "
                         f"{MAX_WIDTH:,} units")
    low = 1 if key in AT_LEAST_ONE else 0
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value < low:
        raise UsageError(f"--set {key}={raw}: must be >= {low}")
    if key in UNIT_INTERVAL and value > 1:
        raise UsageError(f"--set {key}={raw}: must be in [0, 1]")
    if key.endswith("_lr") and value == 0:
        raise UsageError(f"--set {key}={raw}: a learning rate must be positive")
    return value


def apply(cfg: RunConfig, assignment: dict[str, str]) -> RunConfig:
    """A copy of cfg with each `key: raw value` set (keys checked by `check_keys`)."""
    valid = fields_of(cfg.algo)
    sac, loop, method = dataclasses.asdict(cfg.sac), dataclasses.asdict(cfg.loop), dict(cfg.method)
    sections = {"sac": sac, "loop": loop, "method": method}
    for key, raw in assignment.items():
        section, name = key.split(".", 1)
        sections[section][name] = convert(key, valid[key], raw)
    sac["hidden"] = tuple(sac["hidden"])
    return dataclasses.replace(cfg, sac=SACConfig(**sac), loop=LoopConfig(**loop), method=method)


def differences(cfg: RunConfig, preset: RunConfig) -> dict[str, Any]:
    """The dotted fields whose values differ between two configs of one run (for --dry-run)."""
    flat = flatten(cfg.to_dict())
    ref = flatten(preset.to_dict())
    return {k: v for k, v in flat.items() if ref.get(k) != v and k.split(".")[0] in
            ("sac", "loop", "method")}


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= flatten(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = tuple(v) if isinstance(v, list) else v
    return out


def sources(cfg: RunConfig) -> dict[str, str]:
    """Where each dotted value of a resolved (not overridden) config comes from, in the order
    `runs.resolve` applies them: the dataclass default, the env's table, the method's table."""
    from soar_core.hyperparams import env_hyperparams
    from soar_core.methods import SOAR_CRITICS

    method = parse_algo(cfg.algo).method
    table = env_hyperparams(cfg.env)
    own = method.per_env.get(cfg.env, {})
    out: dict[str, str] = {}
    for key in flatten({"sac": cfg.to_dict()["sac"], "loop": cfg.to_dict()["loop"],
                         "method": cfg.method}):
        section, name = key.split(".", 1)
        where = {"sac": "SACConfig default", "loop": "LoopConfig default",
                 "method": f"{method.Config.__name__} default"}[section]
        if section == "loop" and name == "horizon":
            where = "the env's T (envs.py)"
        if name in getattr(table, section):
            where = f"{cfg.env} table (hyperparams.py)"
        if section == "sac" and name in method.sac_overrides:
            where = f"{method.name}.sac_overrides"
        if section == "method" and name in own:
            where = f"{method.name}.per_env[{cfg.env}]"
        if cfg.soar and key == "sac.critics" and cfg.sac.critics == SOAR_CRITICS:
            where = f"+soar: L = {SOAR_CRITICS}"
        if cfg.soar and key == "sac.sigma":
            where = (f"{method.name}.per_env[{cfg.env}]" if "sigma" in own
                     else f"{method.name}.default_sigma")
        out[key] = where
    return out
