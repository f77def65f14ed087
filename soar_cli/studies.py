"""Study files: a whole `soar run` grid in one committed YAML (or TOML) file (see studies/).

Every key is a `soar run` option, spelt as on the command line without the dashes (`algos`,
`envs`, `seeds`, `steps`, `critics`, `critic-reward`, `seeds-per-job`, `out`, `backend`, SLURM
options...); lists are grid axes like comma-separated values, and the `set` mapping holds the
`--set` axes (`sac.kappa: [0.5, 1, 2]`). `description` is for the reader. YAML as in
rl-baselines3-zoo's hyperparameter files (safe_load: data only); `.toml` files are read too.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from soar_core.errors import UsageError, did_you_mean

LISTS = ("algos", "envs", "seeds", "experts", "critics", "clip", "critic-reward", "precision")
SCALARS = ("steps", "backend", "workers", "threads", "seeds-per-job", "parallel", "partition",
           "time-min", "cpus", "gpus", "mem-gb", "account", "qos", "device", "force",
           "keep-best", "tensorboard")
PATHS = {"out": "out_dir", "expert-dir": "expert_dir"}
KEYS = (*LISTS, *SCALARS, *PATHS, "set", "sbatch", "description")


def _param(key: str) -> str:
    return PATHS.get(key) or {"set": "set_"}.get(key) or key.replace("-", "_")


def load_study(path: Path) -> dict[str, Any]:
    """The study's options as `soar run` parameters (names as in its signature)."""
    import yaml

    toml = Path(path).suffix.lower() == ".toml"
    try:
        text = Path(path).read_text()
        data = tomllib.loads(text) if toml else yaml.safe_load(text)
    except OSError as e:
        raise UsageError(f"--study {path}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, yaml.YAMLError, UnicodeDecodeError) as e:
        what = "TOML" if toml else "YAML"
        raise UsageError(f"--study {path}: not valid {what} ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise UsageError(f"--study {path}: expected a mapping of soar run options")
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in KEYS:
            raise UsageError(f"--study {path}: unknown key '{key}'{did_you_mean(key, KEYS)}")
        if key == "description":
            continue
        if key in ("set", "sbatch"):
            if not isinstance(value, dict):
                raise UsageError(f"--study {path}: '{key}' must be a mapping of key: values")
            out[_param(key)] = [f"{k}={_join(v)}" for k, v in value.items()]
        elif key in LISTS:
            out[_param(key)] = _join(value)
        elif key in PATHS:
            out[_param(key)] = Path(value)
        else:
            out[_param(key)] = value
    return out


def _join(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)
