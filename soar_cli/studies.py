"""Study files: a whole `soar run` grid in one committed YAML (or TOML) file (see studies/).

Every key is a `soar run` option, spelt as on the command line without the dashes (`algos`,
`envs`, `seeds`, `steps`, `critics`, `critic-reward`, `seeds-per-job`, `out`, `backend`, SLURM
options...); lists are grid axes like comma-separated values, and the `set` mapping holds the
`--set` axes (`sac.kappa: [0.5, 1, 2]`). `description` is for the reader. YAML as in
rl-baselines3-zoo's hyperparameter files (safe_load: data only); `.toml` files are read too.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from soar_core.errors import UsageError, did_you_mean

LISTS = ("algos", "envs", "seeds", "experts", "critics", "clip", "critic-reward", "precision",
         "ensemble")
INTS = ("steps", "workers", "threads", "seeds-per-job", "parallel", "time-min", "cpus", "gpus")
FLOATS = ("mem-gb",)
STRINGS = ("backend", "partition", "account", "qos", "device")
BOOLS = ("force", "keep-best", "tensorboard", "wandb")
SCALARS = (*INTS, *FLOATS, *STRINGS, *BOOLS)
PATHS = {"out": "out_dir", "expert-dir": "expert_dir"}
KEYS = (*LISTS, *SCALARS, *PATHS, "set", "sbatch", "description", "parts")
MAX_VALUES = 100_000  # scalars in a study once its YAML aliases are expanded (a grid, not a bomb)


def _param(key: str) -> str:
    return PATHS.get(key) or {"set": "set_"}.get(key) or key.replace("-", "_")


def _yaml_loader():
    """yaml.SafeLoader that refuses a mapping with a key twice (YAML would keep the last one
    silently: half a grid lost)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key '{key}'", key_node.start_mark)
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return Loader


def _count(value: Any, limit: int) -> int:
    """Scalars in value, aliases expanded, counting stops past `limit` (shared references make
    this cheap even for a file whose expansion would not fit in memory)."""
    n, stack = 0, [value]
    while stack and n <= limit:
        v = stack.pop()
        if isinstance(v, dict):
            stack.extend(v.keys())
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
        else:
            n += 1
    return n


def part_needs_study(study: Path | None, part: str | None) -> None:
    """`--part` names parts of a `--study` file; alone it means nothing (exit 2)."""
    if part is not None and study is None:
        raise UsageError("--part picks parts of a --study file")


def load_study(path: Path) -> dict[str, Any]:
    """The study's options as `soar run` parameters (names as in its signature), each checked
    against its option's type: a wrong one is one line naming the key (exit 2). A study with
    `parts` is read by `load_parts`."""
    data = _read(path)
    if "parts" in data:
        raise UsageError(f"--study {path}: it has parts ({', '.join(map(str, data['parts']))}); "
                         f"read it with load_parts")
    return _options(data, path)


def load_parts(path: Path, only: list[str] | None = None) -> list[tuple[str | None, dict[str, Any]]]:
    """A study's grids, in file order: one (None, options) without `parts`; with `parts` (a
    mapping of name -> options), one per part, each the top-level options overlaid with the
    part's (a `set` mapping merged key by key, the part's winning). `only` picks parts by name."""
    data = _read(path)
    parts = data.pop("parts", None)
    if parts is None:
        if only:
            raise UsageError(f"--part: {path} has no parts")
        return [(None, _options(data, path))]
    if not isinstance(parts, dict) or not parts or not all(isinstance(v, dict)
                                                          for v in parts.values()):
        raise UsageError(f"--study {path}: 'parts' must be a mapping of name: options")
    unknown = [n for n in only or [] if n not in parts]
    if unknown:
        raise UsageError(f"--part {unknown[0]}: {path} has no such part"
                         f"{did_you_mean(unknown[0], list(map(str, parts)))} (parts: "
                         f"{', '.join(map(str, parts))})")
    out = []
    for name, own in parts.items():
        if only and name not in only:
            continue
        merged = {**data, **own}
        if isinstance(data.get("set"), dict) and isinstance(own.get("set"), dict):
            merged["set"] = {**data["set"], **own["set"]}
        out.append((str(name), _options(merged, path)))
    return out


def _read(path: Path) -> dict[str, Any]:
    """The file as a mapping (YAML with unique keys and bounded aliases, or TOML)."""
    import yaml

    toml = Path(path).suffix.lower() == ".toml"
    try:
        text = Path(path).read_text()
        data = tomllib.loads(text) if toml else yaml.load(text, Loader=_yaml_loader())  # noqa: S506
    except OSError as e:
        raise UsageError(f"--study {path}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, yaml.YAMLError, UnicodeDecodeError) as e:
        what = "TOML" if toml else "YAML"
        text = " ".join(str(e).split())
        raise UsageError(f"--study {path}: not valid {what} ({text[:300]})") from None
    if not isinstance(data, dict):
        raise UsageError(f"--study {path}: expected a mapping of soar run options")
    if _count(data, MAX_VALUES) > MAX_VALUES:
        raise UsageError(f"--study {path}: more than {MAX_VALUES:,} values once its YAML aliases "
                         f"are expanded; a study is a grid of options, not a data file")
    return data


def _options(data: dict[str, Any], path: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in KEYS:
            raise UsageError(f"--study {path}: unknown key '{key}'{did_you_mean(str(key), KEYS)}")
        if key == "description":
            continue
        if key in ("set", "sbatch"):
            if not isinstance(value, dict):
                raise UsageError(f"--study {path}: '{key}' must be a mapping of key: values")
            out[_param(key)] = [f"{k}={_join(v, path, f'{key}: {k}')}" for k, v in value.items()]
        elif key in LISTS:
            out[_param(key)] = _join(value, path, key)
        elif key in PATHS:
            if not isinstance(value, str) or not value:
                raise UsageError(f"--study {path}: '{key}' must be a folder path, got {value!r}")
            out[_param(key)] = Path(value)
        else:
            out[_param(key)] = _scalar(key, value, path)
    return out


def _scalar(key: str, value: Any, path: Path) -> Any:
    """value as the type of option `key` (an integer may be written 1500, 1.5e3 or 1500.0)."""
    def bad(want: str) -> UsageError:
        return UsageError(f"--study {path}: '{key}' must be {want}, got {value!r}")

    if key in BOOLS:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if key in STRINGS:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise bad("an integer" if key in INTS else "a number")
    try:
        number = float(value)
    except ValueError:
        raise bad("an integer" if key in INTS else "a number") from None
    if not math.isfinite(number):
        raise bad("finite")
    if key in FLOATS:
        return number
    if not number.is_integer():
        raise bad("an integer")
    return int(number)


def _join(value: Any, path: Path, key: str) -> str:
    """A list axis (or one value) as the comma-separated text its command-line option takes."""
    values = value if isinstance(value, list) else [value]
    if not values or any(isinstance(v, (list, dict)) or v is None for v in values):
        raise UsageError(f"--study {path}: '{key}' must be a value or a list of values, got "
                         f"{str(value)[:80]}")
    return ",".join(map(str, values))
