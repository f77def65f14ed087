"""Expert demonstrations on disk: `expert_data/<env>/demos.npz` + `expert_data/<env>/meta.json`.

demos.npz (numpy, compressed), all arrays flat over time with episodes back to back:
  observations       [N, obs_dim] float32   s_t
  actions            [N, act_dim] float32   a_t, the action taken in s_t
  next_observations  [N, obs_dim] float32   s_{t+1}, the state a_t led to
  rewards            [N]          float32   the environment's reward of (s_t, a_t) (never read
                                            by the learners; kept for checks and importers)
  terminated         [N]          bool      s_{t+1} is terminal
  episode_lengths    [E]          int64     sum == N
meta.json: env, episodes, obs_dim, act_dim, expert_return / expert_return_std (deterministic,
mean-action rollouts), expert_stochastic_return / _std, random_return / _std (uniform-random
policy, the 0 of D4RL-style normalisation), source (how it was made), and free-form provenance.
Anyone can produce this by hand with `numpy.savez_compressed` and `json.dump`.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soar_core.errors import SoarError

ARRAYS = ("observations", "actions", "next_observations", "rewards", "terminated", "episode_lengths")
DEFAULT_ROOT = Path("expert_data")


@dataclass
class ExpertData:
    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    episode_lengths: np.ndarray
    meta: dict[str, Any]

    @property
    def episodes(self) -> int:
        return len(self.episode_lengths)

    def first(self, n: int) -> ExpertData:
        """The first n demonstrations (the paper uses 16, or 1 in the appendix)."""
        if n > self.episodes:
            raise SoarError(f"asked for {n} expert episodes but {self.meta.get('env')} has {self.episodes}")
        end = int(self.episode_lengths[:n].sum())
        return ExpertData(self.observations[:end], self.actions[:end], self.next_observations[:end],
                          self.rewards[:end], self.terminated[:end], self.episode_lengths[:n].copy(),
                          dict(self.meta, episodes=n))

    def episode_slices(self) -> list[slice]:
        ends = np.cumsum(self.episode_lengths)
        return [slice(int(e - n), int(e)) for n, e in zip(self.episode_lengths, ends, strict=True)]


def dataset_dir(env_id: str, root: Path = DEFAULT_ROOT) -> Path:
    return Path(root) / env_id


def atomic_write_bytes(path: Path, write) -> None:
    """Write through a temp file in the same folder and rename: readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o644)  # mkstemp makes files private; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_expert(data: ExpertData, env_id: str, root: Path = DEFAULT_ROOT) -> Path:
    d = dataset_dir(env_id, root)
    arrays = {k: getattr(data, k) for k in ARRAYS}
    atomic_write_bytes(d / "demos.npz", lambda f: np.savez_compressed(f, **arrays))
    meta = dict(data.meta, env=env_id, episodes=data.episodes,
                obs_dim=int(data.observations.shape[1]), act_dim=int(data.actions.shape[1]))
    atomic_write_bytes(d / "meta.json", lambda f: f.write(json.dumps(meta, indent=2).encode()))
    return d


def read_meta(env_id: str, root: Path = DEFAULT_ROOT) -> dict[str, Any] | None:
    p = dataset_dir(env_id, root) / "meta.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (json.JSONDecodeError, OSError) as e:
        raise SoarError(f"expert metadata {p} is unreadable: {e}") from None


def load_expert(env_id: str, root: Path = DEFAULT_ROOT, obs_dim: int | None = None,
                act_dim: int | None = None) -> ExpertData:
    """Load and validate a dataset; every defect is a one-line `SoarError`."""
    d = dataset_dir(env_id, root)
    path = d / "demos.npz"
    if not path.exists():
        raise SoarError(f"no expert data for {env_id} at {path}: run `soar collect-experts --envs {env_id}`")
    meta = read_meta(env_id, root) or {}
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ARRAYS if k not in z.files]
            if missing:
                raise SoarError(f"expert file {path} is malformed: missing {', '.join(missing)}")
            arrays = {k: z[k] for k in ARRAYS}
    except SoarError:
        raise
    except Exception as e:  # zip/pickle/format errors all mean the same thing to the user
        raise SoarError(f"expert file {path} is corrupt or truncated ({type(e).__name__})") from None
    data = ExpertData(**arrays, meta=meta)
    validate(data, path, obs_dim, act_dim)
    return data


def validate(data: ExpertData, path: Path, obs_dim: int | None, act_dim: int | None) -> None:
    n = len(data.observations)
    if data.observations.ndim != 2 or data.actions.ndim != 2:
        raise SoarError(f"expert file {path} is malformed: observations and actions must be 2-D")
    for k in ("actions", "next_observations", "rewards", "terminated"):
        if len(getattr(data, k)) != n:
            raise SoarError(f"expert file {path} is malformed: {k} has {len(getattr(data, k))} rows, "
                            f"observations {n}")
    if data.episodes == 0 or int(data.episode_lengths.sum()) != n or (data.episode_lengths <= 0).any():
        raise SoarError(f"expert file {path} is malformed: episode_lengths do not add up to {n} steps")
    if obs_dim is not None and data.observations.shape[1] != obs_dim:
        raise SoarError(f"expert file {path} has observations of size {data.observations.shape[1]}, "
                        f"the environment has {obs_dim}")
    if act_dim is not None and data.actions.shape[1] != act_dim:
        raise SoarError(f"expert file {path} has actions of size {data.actions.shape[1]}, "
                        f"the environment has {act_dim}")
    for k in ("observations", "actions", "next_observations"):
        if not np.isfinite(getattr(data, k)).all():
            raise SoarError(f"expert file {path} contains NaN or inf in {k}")
