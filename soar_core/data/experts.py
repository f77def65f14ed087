"""Expert demonstrations on disk: `expert_data/<env>/demos.npz` + `expert_data/<env>/meta.json`.

demos.npz (numpy, compressed), all arrays flat over time with episodes back to back:
  observations       [N, obs_dim] float32   s_t
  actions            [N, act_dim] float32   a_t, the action taken in s_t
  next_observations  [N, obs_dim] float32   s_{t+1}, the state a_t led to
                                            (so next_observations[t] == observations[t + 1]
                                            inside an episode; checked on load)
  rewards            [N]          float32   the environment's reward of (s_t, a_t), NaN where
                                            unknown (never read by the learners; kept for
                                            checks and importers)
  terminated         [N]          bool      s_{t+1} is terminal (false at a time-limit end)
  episode_lengths    [E]          int64     sum == N
Compact form (what soar writes when the pairs chain, as rollouts always do): no
next_observations, but
  final_observations [E, obs_dim] float32   each episode's last s_{t+1}
from which the loader rebuilds next_observations (observations shifted by one inside each
episode); a file that stores next_observations is read as it is.
meta.json: env, episodes, obs_dim, act_dim, expert_return / expert_return_std (deterministic,
mean-action rollouts; null when unknown), expert_return_source (how that number was obtained:
`rollouts`, `argument`, `file`, `rewards`, `replay` or `unknown`), expert_stochastic_return /
_std, random_return / _std (uniform-random policy over `random_episodes` >= 100 episodes, the 0
of D4RL-style normalisation), source (how the data was made), and free-form provenance
(train_steps, seed, versions, import path, ...).
An unfinished expert training may leave `carry.pt` (its state less the replay buffer, which
`soar collect-experts` continues from; see `soar_core.demos.collect`) and `carry.json` (where it is:
steps, last evaluation, wall time) beside them, or in their place.
Anyone can produce this by hand with `numpy.savez_compressed` and `json.dump`, or import a file
with `soar collect-experts --import PATH --env ENV` (the paper's states.pt/actions.pt, a Minari
dataset, or a plain .npz; see `soar_core.demos.importers`).

Why soar keeps its own format rather than Minari's: a dataset is two small files that numpy
and any JSON reader open with no extra dependency, that diff and archive well, and whose six
arrays are exactly the aligned (s_t, a_t, s_{t+1}) pairs the learners consume, so what a
researcher inspects is what the methods see; the reference scores that normalisation needs
(expert and random return, and where the expert return came from) sit next to the data in
meta.json. Minari is supported at the boundary instead: `--import` reads a local Minari
dataset and `--export-minari DIR` writes soar's data as one (with ref_min_score /
ref_max_score set), for use with other offline-RL and imitation tools.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soar_core.data.envs import ENVIRONMENTS
from soar_core.data.episodes import Episodes
from soar_core.data.paths import default_expert_root
from soar_core.errors import SoarError
from soar_core.files import atomic_write_bytes, atomic_write_text

CARRY, CARRY_INFO = "carry.pt", "carry.json"  # an unfinished training (collect.py)
ARRAYS = ("observations", "actions", "next_observations", "rewards", "terminated",
          "episode_lengths")
DTYPES = {"observations": np.float32, "actions": np.float32, "next_observations": np.float32,
          "rewards": np.float32, "terminated": np.bool_, "episode_lengths": np.int64}
RETURN_SOURCES = ("rollouts", "argument", "file", "rewards", "replay", "unknown")
DEFAULT_ROOT = default_expert_root()  # see soar_core.data.paths: found from any folder


@dataclass
class ExpertData(Episodes):
    """Demonstrations: the flat episode layout of `Episodes` plus the dataset's metadata."""

    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return len(self.episode_lengths)

    def first(self, n: int) -> ExpertData:
        """The first n demonstrations (the paper uses 16, or 1 in the appendix)."""
        if n > self.episodes:
            raise SoarError(f"asked for {n} expert episodes but {self.meta.get('env')} has "
                            f"{self.episodes}")
        end = int(self.episode_lengths[:n].sum())
        return ExpertData(self.observations[:end], self.actions[:end],
                          self.next_observations[:end], self.rewards[:end],
                          self.terminated[:end], self.episode_lengths[:n].copy(),
                          dict(self.meta, episodes=n))

    def episode_returns(self) -> np.ndarray:
        """Sum of the stored rewards per episode (NaN where a reward is unknown)."""
        starts = np.cumsum(self.episode_lengths) - self.episode_lengths
        return np.add.reduceat(self.rewards.astype(np.float64), starts)


@functools.lru_cache(maxsize=64)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()[:12]


def fingerprint(env_id: str, root: Path = DEFAULT_ROOT) -> str:
    """A short hash of env_id's demos.npz ("" if absent): part of a run's id, so re-collected
    or re-imported demonstrations never count as the data a finished run was trained on."""
    p = dataset_dir(env_id, root) / "demos.npz"
    if not p.exists():
        return ""
    st = p.stat()
    return _file_digest(str(p.resolve()), st.st_mtime_ns, st.st_size)


def dataset_dir(env_id: str, root: Path = DEFAULT_ROOT) -> Path:
    return Path(root) / env_id


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def compact(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The compact form of a dataset's arrays when its next observations chain (each is the
    next step's observation inside its episode), else the arrays as they are."""
    obs, nxt, lengths = arrays["observations"], arrays["next_observations"], \
        arrays["episode_lengths"]
    ends = np.cumsum(lengths) - 1
    inside = np.ones(len(obs), bool)
    inside[ends] = False
    if not np.array_equal(nxt[inside], obs[1:][inside[:-1]]):
        return arrays
    out = {k: v for k, v in arrays.items() if k != "next_observations"}
    out["final_observations"] = nxt[ends]
    return out


def expand(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """next_observations of a compact dataset, rebuilt (inverse of `compact`)."""
    if "next_observations" in arrays or "final_observations" not in arrays:
        return arrays
    obs, final = arrays["observations"], arrays["final_observations"]
    lengths = np.asarray(arrays["episode_lengths"])
    if len(final) != len(lengths) or lengths.sum() != len(obs) or (lengths < 1).any():
        raise SoarError("final_observations does not match episode_lengths")
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    nxt[np.cumsum(lengths) - 1] = final
    out = {k: v for k, v in arrays.items() if k != "final_observations"}
    out["next_observations"] = nxt
    return out


def save_expert(data: ExpertData, env_id: str, root: Path = DEFAULT_ROOT) -> Path:
    """Write demos.npz (compressed, float32, compact when the pairs chain) and meta.json."""
    d = dataset_dir(env_id, root)
    arrays = compact({k: np.asarray(getattr(data, k), DTYPES[k]) for k in ARRAYS})
    atomic_write_bytes(d / "demos.npz", lambda f: np.savez_compressed(f, **arrays))
    meta = dict(data.meta, env=env_id, episodes=data.episodes,
                obs_dim=int(data.observations.shape[1]), act_dim=int(data.actions.shape[1]))
    meta = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in meta.items()}  # JSON has no NaN
    text = json.dumps(meta, indent=2, default=_json_default)
    atomic_write_text(d / "meta.json", text)
    return d


def read_meta(env_id: str, root: Path = DEFAULT_ROOT) -> dict[str, Any] | None:
    p = dataset_dir(env_id, root) / "meta.json"
    if not p.exists():
        return None
    try:
        meta = json.loads(p.read_text())
    except (json.JSONDecodeError, OSError, UnicodeDecodeError) as e:
        raise SoarError(f"expert metadata {p} is unreadable: {str(e).splitlines()[0]}") from None
    if not isinstance(meta, dict):
        raise SoarError(f"expert metadata {p} is unreadable: not a JSON object")
    return meta


def read_carry(env_id: str, root: Path = DEFAULT_ROOT) -> dict[str, Any] | None:
    """carry.json of an unfinished expert training (None: none, or unreadable, or its `step`
    not a count); a `det_return` that is not a number is dropped."""
    try:
        info = json.loads((dataset_dir(env_id, root) / CARRY_INFO).read_text())
    except (json.JSONDecodeError, OSError, UnicodeDecodeError):
        return None
    if not isinstance(info, dict):
        return None
    step = info.get("step", 0)
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        return None
    last = info.get("det_return")
    if last is not None and (isinstance(last, bool) or not isinstance(last, (int, float))):
        info = {k: v for k, v in info.items() if k != "det_return"}
    return info


def load_expert(env_id: str, root: Path = DEFAULT_ROOT, obs_dim: int | None = None,
                act_dim: int | None = None) -> ExpertData:
    """Load and validate a dataset; every defect is a one-line `SoarError`."""
    d = dataset_dir(env_id, root)
    path = d / "demos.npz"
    if not path.exists():
        raise SoarError(f"no expert data for {env_id} at {path}: run "
                        f"`soar collect-experts --envs {env_id}`")
    meta = read_meta(env_id, root) or {}
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = expand({k: z[k] for k in z.files})
            missing = [k for k in ARRAYS if k not in stored]
            if missing:
                raise SoarError(f"expert file {path} is malformed: missing {', '.join(missing)}")
            arrays = {k: stored[k] for k in ARRAYS}
    except SoarError:
        raise
    except Exception as e:  # zip/pickle/format errors all mean the same thing to the user
        raise SoarError(f"expert file {path} is corrupt or truncated ({type(e).__name__}); "
                        f"re-create it (`soar collect-experts --envs {env_id} --force`)") from None
    data = as_expert_data(arrays, meta, path)
    known = ENVIRONMENTS.get(env_id)
    validate(data, path, obs_dim, act_dim, known.act_limit if known else None)
    named = meta.get("env")
    if named is not None and named != env_id:
        raise SoarError(f"expert metadata {d / 'meta.json'} is for {named}, not {env_id}")
    return data


def as_expert_data(arrays: dict[str, np.ndarray], meta: dict[str, Any],
                   path: Path | str) -> ExpertData:
    """Cast the arrays to soar's dtypes (a hand-made float64 file is fine); one-line errors."""
    out = {}
    for k in ARRAYS:
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "biuf":
            raise SoarError(f"expert file {path} is malformed: {k} has dtype {a.dtype}")
        out[k] = a.astype(DTYPES[k], copy=False)
    return ExpertData(**out, meta=meta)


MAX_ABS_OBS = 1e6  # MuJoCo observations are far below this; beyond it the data is broken
ACTION_TOLERANCE = 1e-3  # actions may exceed the box by this fraction of its half-width


def validate(data: ExpertData, path: Path | str, obs_dim: int | None = None,
             act_dim: int | None = None, act_limit: float | None = None) -> None:
    """Shapes, episode structure, NaN, value ranges (actions in the box, observations of a sane
    magnitude), and that the pairs are aligned; one-line `SoarError`s."""
    n = len(data.observations)
    if data.observations.ndim != 2 or data.actions.ndim != 2 or data.next_observations.ndim != 2:
        raise SoarError(f"expert file {path} is malformed: observations, next_observations and "
                        f"actions must be 2-D [steps, dim]")
    if data.next_observations.shape[1] != data.observations.shape[1]:
        raise SoarError(f"expert file {path} is malformed: next_observations have size "
                        f"{data.next_observations.shape[1]}, observations "
                        f"{data.observations.shape[1]}")
    if data.episode_lengths.ndim != 1 or data.rewards.ndim != 1 or data.terminated.ndim != 1:
        raise SoarError(f"expert file {path} is malformed: rewards, terminated and "
                        f"episode_lengths must be 1-D")
    for k in ("actions", "next_observations", "rewards", "terminated"):
        if len(getattr(data, k)) != n:
            raise SoarError(f"expert file {path} is malformed: {k} has "
                            f"{len(getattr(data, k))} rows, observations {n}")
    lengths = data.episode_lengths
    if data.episodes == 0 or int(lengths.sum()) != n or (lengths <= 0).any():
        raise SoarError(f"expert file {path} is malformed: episode_lengths do not add up to "
                        f"{n} steps")
    expected = data.meta.get("episodes")
    if expected is not None and (isinstance(expected, bool) or not isinstance(expected, int)
                                 or expected <= 0):
        raise SoarError(f"expert metadata beside {path} is malformed: episodes is {expected!r}, "
                        f"not a positive integer")
    if isinstance(expected, int) and expected != data.episodes:
        raise SoarError(f"expert file {path} is truncated: meta.json says {expected} episodes, "
                        f"the file holds {data.episodes}")
    if obs_dim is not None and data.observations.shape[1] != obs_dim:
        raise SoarError(f"expert file {path} has observations of size "
                        f"{data.observations.shape[1]}, the environment has {obs_dim}")
    if act_dim is not None and data.actions.shape[1] != act_dim:
        raise SoarError(f"expert file {path} has actions of size {data.actions.shape[1]}, "
                        f"the environment has {act_dim}")
    for k in ("observations", "actions", "next_observations"):
        if not np.isfinite(getattr(data, k)).all():
            raise SoarError(f"expert file {path} contains NaN or inf in {k}")
    for k in ("observations", "next_observations"):
        big = float(np.abs(getattr(data, k)).max(initial=0.0))
        if big > MAX_ABS_OBS:
            raise SoarError(f"expert file {path} has {k} of magnitude {big:.3g} (above "
                            f"{MAX_ABS_OBS:.0g}): not observations of this environment")
    if act_limit is not None:
        worst = float(np.abs(data.actions).max(initial=0.0))
        if worst > act_limit * (1 + ACTION_TOLERANCE):
            raise SoarError(f"expert file {path} has actions up to {worst:.4g}, outside the "
                            f"action box [-{act_limit:g}, {act_limit:g}]")
    inside = np.ones(n, bool)  # step t whose successor t + 1 is in the same episode
    inside[np.cumsum(data.episode_lengths) - 1] = False
    differs = np.zeros(n, bool)
    differs[:-1] = (data.next_observations[:-1] != data.observations[1:]).any(axis=1)
    bad = np.flatnonzero(inside & differs)
    if len(bad):
        raise SoarError(f"expert file {path} is misaligned: next_observations[{bad[0]}] != "
                        f"observations[{bad[0] + 1}] inside an episode ({len(bad)} such steps)")


def meta_warnings(meta: dict[str, Any] | None) -> list[str]:
    """Non-fatal problems of a dataset's reference scores, one line each (empty: all good)."""
    if not meta:
        return []
    env = meta.get("env", "?")
    e, r = meta.get("expert_return"), meta.get("random_return")
    out = []
    if e is None:
        out.append(f"{env}: the expert return is unknown (expert_return_source "
                   f"{meta.get('expert_return_source', 'unknown')}); only raw returns can be "
                   f"reported")
    if r is None:
        out.append(f"{env}: the random-policy return is unknown; D4RL-style normalisation "
                   f"is unavailable")
    if e is not None and r is not None and e < r:
        out.append(f"{env}: the expert's return {e:.1f} is below the random policy's {r:.1f}; "
                   f"the demonstrations are probably not expert data")
    shortest, horizon = meta.get("min_episode_length"), meta.get("horizon")
    if shortest is not None and horizon and shortest < horizon:
        full = meta.get("episodes_full_length", "?")
        out.append(f"{env}: only {full} of {meta.get('episodes', '?')} demonstrations run the full "
                   f"{horizon} steps (the shortest {shortest}): the expert sometimes falls")
    return out


def expert_warnings(env_id: str, root: Path = DEFAULT_ROOT) -> list[str]:
    """`meta_warnings` of env_id's dataset under root, for `soar run` to print to stderr."""
    try:
        return meta_warnings(read_meta(env_id, root))
    except SoarError:
        return []  # an unreadable meta.json is load_expert's error to report
