"""Study files: a whole `soar run` grid in one committed TOML file (see studies/).

Every key is a `soar run` option, spelt as on the command line without the dashes (`algos`,
`envs`, `seeds`, `steps`, `critics`, `critic-reward`, `seeds-per-job`, `out`, `backend`, SLURM
options...); lists are grid axes like comma-separated values, and the `[set]` table holds the
`--set` axes (`"sac.kappa" = [0.5, 1, 2]`). `description` is for the reader. TOML because it
needs no dependency (Python's tomllib) and has real lists and numbers.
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
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise UsageError(f"--study {path}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"--study {path}: not valid TOML ({str(e).splitlines()[0]})") from None
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in KEYS:
            raise UsageError(f"--study {path}: unknown key '{key}'{did_you_mean(key, KEYS)}")
        if key == "description":
            continue
        if key in ("set", "sbatch"):
            if not isinstance(value, dict):
                raise UsageError(f"--study {path}: '{key}' must be a table ([{key}])")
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
