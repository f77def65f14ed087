"""Demonstrations made elsewhere, turned into soar's format (`soar collect-experts --import`).

Three inputs, recognised from the path:

* **The paper's format** (IL-SOAR's public code): a folder with `states.pt` and `actions.pt`
  (or `states/<env>.pt` and `actions/<env>.pt`), or the two files given as two `--import`
  paths. Each holds a torch-saved tensor [episodes, T, dim] (or [T, dim] for one episode).
  Row t of `states` is the observation *after* step t (s_1 .. s_T; s_0 is not stored) and
  row t of `actions` is a_t, the action taken at step t (a_0 .. a_{T-1}).
  Alignment: s_0 cannot be recovered (MuJoCo resets add random noise to the initial state),
  so the first action of each episode is dropped and the pairs are
      (s_t, a_t, s_{t+1}) = (states[t-1], actions[t], states[t])   for t = 1 .. T-1,
  i.e. T-1 aligned steps per episode. Inventing s_0 (e.g. the noiseless reset state) would put
  a wrong state-action pair into every demonstration; losing one step in T costs nothing.
  On MuJoCo environments the importer checks this alignment by replaying every pair in the
  simulator (`soar_core.demos.replay`) and records how well the replayed s_{t+1} matches the stored one.
* **A Minari dataset**: the dataset folder (the one holding `data/`), its `data/` folder, or
  the id of a dataset in the local Minari store. Observations and actions must be arrays
  (Box spaces). Episode i gives (obs[t], act[t], obs[t+1]) for t < len(episode).
* **A plain .npz** (or a soar dataset folder with demos.npz + meta.json), with soar's keys
  (see `soar_core.data.experts`): `observations` and `actions` are required; episodes are given by
  `episode_lengths` [E], or `episode_starts` [N] (bool, true at each episode's first step), or
  per-episode 3-D arrays [E, T, dim] (optionally with `episode_lengths` for padded ones; an
  `observations` array of [E, T+1, dim] carries the final state); without any of these, the
  episode boundaries are where `next_observations[t] != observations[t+1]`.
  `next_observations` is optional (without it the last step of each episode, whose successor
  is unknown, is dropped); `rewards` and `terminated` (or `terminals`) are optional.

Every import measures the uniform-random return itself and records `expert_return_source`:
`argument` (--expert-return), `file` (the imported file's own metadata), `rewards` (the
rewards stored with the data), `replay` (rewards recomputed by stepping the simulator from each
stored state: MuJoCo observations omit the x (and y) position, but the reward terms depend on
its change only, so the state is rebuilt with x = 0; velocities clipped in the observation,
as Hopper's at +-10, make those steps approximate; for the paper's format the dropped first
step is estimated from the noiseless reset state), or `unknown`.
"""

from __future__ import annotations

import math
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soar_core.data.envs import env_info, make_env
from soar_core.data.experts import (
    DEFAULT_ROOT,
    ExpertData,
    as_expert_data,
    dataset_dir,
    save_expert,
    validate,
)
from soar_core.demos.replay import first_step_rewards, is_mujoco, replay
from soar_core.errors import SoarError


@dataclass
class Raw:
    """What a reader found: flat arrays (rewards/terminated may be unknown) plus notes."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    episode_lengths: np.ndarray
    rewards: np.ndarray | None = None
    terminated: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)  # the file's own metadata, if any
    notes: dict[str, Any] = field(default_factory=dict)  # provenance recorded in meta.json
    first_actions: np.ndarray | None = None  # paper format: a_0 per episode (s_0 unknown)
    warnings: list[str] = field(default_factory=list)


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


# ------------------------------------------------------------------------------- detect
def detect(paths: list[Path]) -> tuple[str, list[Path]]:
    """(format, the files to read) for the paths given to `--import`."""
    paths = [Path(p) for p in paths]
    if len(paths) == 2:
        names = [p.name.lower() for p in paths]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            raise SoarError(f"--import: no such file {', '.join(missing)}")
        if "action" in names[0] and "state" in names[1]:
            paths = paths[::-1]
        return "paper", paths
    if len(paths) != 1:
        raise SoarError(f"--import takes one path (a folder or file) or two (states and actions "
                        f"files), got {len(paths)}")
    p = paths[0]
    if p.is_dir():
        if (p / "states.pt").is_file() and (p / "actions.pt").is_file():
            return "paper", [p / "states.pt", p / "actions.pt"]
        if (p / "demos.npz").is_file():
            return "npz", [p / "demos.npz"]
        if (p / "data" / "metadata.json").is_file() or (p / "metadata.json").is_file():
            return "minari", [p]
        if (p / "states").is_dir() and (p / "actions").is_dir():
            return "paper", [p / "states", p / "actions"]  # the public code's layout, per env
        raise SoarError(f"--import {p}: not a recognised dataset folder (expected states.pt and "
                        f"actions.pt, demos.npz, or a Minari dataset)")
    if p.is_file():
        if p.suffix == ".npz":
            return "npz", [p]
        raise SoarError(f"--import {p}: a single file must be a .npz (the paper's format is a "
                        f"folder or two files: states and actions)")
    if "/" in str(p) and not str(p).startswith((".", "/")):
        return "minari", [p]  # perhaps a dataset id in the local Minari store
    raise SoarError(f"--import: no such file or folder {p}")


# ------------------------------------------------------------------------ paper's format
def _load_tensor(path: Path) -> np.ndarray:
    import torch

    try:
        x = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 (pickle, zip and torch errors alike)
        raise SoarError(f"cannot read {path} as a torch-saved tensor ({_first_line(e)})") from None
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    if not isinstance(x, np.ndarray) or x.dtype.kind not in "biuf":
        raise SoarError(f"{path} does not hold a numeric tensor (found {type(x).__name__})")
    x = x.astype(np.float32, copy=False)
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3:
        raise SoarError(f"{path} has shape {tuple(x.shape)}; expected [episodes, T, dim]")
    return x


def read_paper(states_path: Path, actions_path: Path, env_id: str) -> Raw:
    if states_path.is_dir():  # states/<env>.pt and actions/<env>.pt
        states_path, actions_path = states_path / f"{env_id}.pt", actions_path / f"{env_id}.pt"
        for p in (states_path, actions_path):
            if not p.is_file():
                raise SoarError(f"--import: no {p} for {env_id}")
    s, a = _load_tensor(states_path), _load_tensor(actions_path)
    info = env_info(env_id)
    if s.shape[2] != info.obs_dim and a.shape[2] == info.obs_dim and s.shape[2] == info.act_dim:
        s, a = a, s  # given in the other order
        states_path, actions_path = actions_path, states_path
    if s.shape[:2] != a.shape[:2]:
        raise SoarError(f"states {states_path} have shape {tuple(s.shape)} but actions "
                        f"{actions_path} have {tuple(a.shape)}: episodes and T must agree")
    E, T = s.shape[:2]
    if T < 2:
        raise SoarError(f"{states_path}: episodes of {T} step(s) hold no aligned pair")
    obs = s[:, :-1].reshape(E * (T - 1), -1)  # s_t = states[t-1], t = 1 .. T-1
    act = a[:, 1:].reshape(E * (T - 1), -1)  # a_t = actions[t]
    nxt = s[:, 1:].reshape(E * (T - 1), -1)  # s_{t+1} = states[t]
    return Raw(obs, act, nxt, np.full(E, T - 1, np.int64), first_actions=a[:, 0].copy(),
               notes={"import_alignment": "paper format: states[t] = s_{t+1}, actions[t] = a_t; "
                      "pairs (s_t, a_t, s_{t+1}) = (states[t-1], actions[t], states[t]) for "
                      f"t = 1..T-1 (s_0 not stored, so a_0 is dropped): {T - 1} of {T} steps "
                      "per episode",
                      "import_files": [str(states_path.resolve()), str(actions_path.resolve())],
                      "import_shape": [E, T]})


# ----------------------------------------------------------------------------- Minari
def _minari():
    try:
        import minari
    except ImportError:
        raise SoarError("Minari datasets need the minari package (pip install minari)") from None
    return minari


def read_minari(path: Path) -> Raw:
    minari = _minari()
    if path.exists():
        data_path = path / "data" if (path / "data" / "metadata.json").is_file() else path
    else:
        from minari.storage.datasets_root_dir import get_dataset_path

        data_path = get_dataset_path(str(path)) / "data"
        if not data_path.is_dir():
            raise SoarError(f"--import: no such file or folder {path} (nor a local Minari "
                            f"dataset of that id)")
    try:
        ds = minari.MinariDataset(data_path)
        episodes = list(ds.iterate_episodes())
        metadata = dict(ds.storage.metadata)
    except Exception as e:  # noqa: BLE001 (arrow, json, space errors alike)
        raise SoarError(f"cannot read the Minari dataset at {path} ({_first_line(e)})") from None
    if not episodes:
        raise SoarError(f"the Minari dataset at {path} holds no episodes")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "a", "n", "r", "t")}
    for ep in episodes:
        o, a = ep.observations, ep.actions
        if not isinstance(o, np.ndarray) or not isinstance(a, np.ndarray):
            raise SoarError(f"the Minari dataset at {path} has dict or tuple observations or "
                            f"actions; soar reads array (Box) spaces only")
        n = len(ep.rewards)
        if len(o) != n + 1 or len(a) != n:
            raise SoarError(f"the Minari dataset at {path} is malformed: episode {ep.id} has "
                            f"{len(o)} observations for {len(a)} actions")
        parts["o"].append(o[:-1].reshape(n, -1))
        parts["n"].append(o[1:].reshape(n, -1))
        parts["a"].append(a.reshape(n, -1))
        parts["r"].append(np.asarray(ep.rewards, np.float32))
        parts["t"].append(np.asarray(ep.terminations, bool))
    soar_meta = metadata.get("soar_meta") if isinstance(metadata.get("soar_meta"), dict) else {}
    env_spec = metadata.get("env_spec")
    spec_id = None
    if isinstance(env_spec, str):
        try:
            import json

            spec_id = json.loads(env_spec).get("id")
        except (ValueError, AttributeError):
            spec_id = None
    notes = {"import_files": [str(Path(data_path).resolve())],
             "minari_dataset_id": metadata.get("dataset_id"), "minari_env": spec_id,
             "minari_ref_max_score": metadata.get("ref_max_score"),
             "minari_ref_min_score": metadata.get("ref_min_score"),
             "import_alignment": "Minari: pairs (obs[t], act[t], obs[t+1]) of each episode"}
    raw = Raw(*(np.concatenate(parts[k]) for k in ("o", "a", "n")),
              np.array([len(r) for r in parts["r"]], np.int64),
              np.concatenate(parts["r"]), np.concatenate(parts["t"]), meta=soar_meta, notes=notes)
    return raw


# -------------------------------------------------------------------------------- npz
def _episode_lengths_from_breaks(obs: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    breaks = np.flatnonzero((nxt[:-1] != obs[1:]).any(axis=1)) + 1
    return np.diff(np.r_[0, breaks, len(obs)]).astype(np.int64)


def read_npz(path: Path) -> Raw:
    meta: dict[str, Any] = {}
    side = path.parent / "meta.json"
    if path.name == "demos.npz" and side.is_file():
        import json

        try:
            meta = json.loads(side.read_text())
        except (ValueError, OSError):
            meta = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 (zip and format errors alike)
        raise SoarError(f"cannot read {path} as a .npz file: corrupt or truncated "
                        f"({type(e).__name__})") from None
    for k in ("observations", "actions"):
        if k not in arrays:
            raise SoarError(f"{path} lacks the array '{k}' (keys: {', '.join(sorted(arrays))})")
    obs, act = arrays["observations"], arrays["actions"]
    nxt = arrays.get("next_observations")
    rew = arrays.get("rewards")
    term = arrays.get("terminated", arrays.get("terminals"))
    lengths = arrays.get("episode_lengths")
    notes: dict[str, Any] = {"import_files": [str(path.resolve())]}
    if obs.ndim == 3:  # per-episode arrays [E, T(+1), dim]
        E, T = act.shape[:2]
        if act.ndim != 3 or len(obs) != E or obs.shape[1] not in (T, T + 1):
            raise SoarError(f"{path}: per-episode arrays must be observations [E, T or T+1, d] "
                            f"and actions [E, T, a]; got {obs.shape} and {act.shape}")
        lengths = np.full(E, T, np.int64) if lengths is None else np.asarray(lengths, np.int64)
        if lengths.shape != (E,) or (lengths > T).any():
            raise SoarError(f"{path}: episode_lengths must be [E] values <= T = {T}")
        if obs.shape[1] == T + 1:
            nxt = obs[:, 1:]
            obs = obs[:, :-1]
        valid = np.arange(T)[None] < lengths[:, None]
        obs, act = obs[valid], act[valid]
        nxt = None if nxt is None else nxt[valid]
        rew = None if rew is None else rew[valid]
        term = None if term is None else term[valid]
        notes["import_alignment"] = "npz: per-episode arrays [E, T, dim]"
    else:
        if "episode_starts" in arrays and lengths is None:
            starts = np.flatnonzero(np.asarray(arrays["episode_starts"], bool))
            if len(starts) == 0 or starts[0] != 0:
                raise SoarError(f"{path}: episode_starts must be true at step 0")
            lengths = np.diff(np.r_[starts, len(obs)]).astype(np.int64)
        elif lengths is None:
            if nxt is None:
                raise SoarError(f"{path}: give episode_lengths, episode_starts or "
                                f"next_observations so that episodes can be told apart")
            lengths = _episode_lengths_from_breaks(obs, nxt)
            notes["import_episodes_from"] = "next_observations breaks"
        notes["import_alignment"] = "npz: flat arrays, pairs (observations[t], actions[t], " \
                                    "next_observations[t])"
    lengths = np.asarray(lengths, np.int64)
    if lengths.ndim != 1 or int(lengths.sum()) != len(obs) or (lengths <= 0).any():
        raise SoarError(f"{path}: episode lengths do not add up to the {len(obs)} steps")
    if nxt is None:  # successor = the next row inside the episode; the last step is dropped
        ends = np.cumsum(lengths)
        keep = np.ones(len(obs), bool)
        keep[ends - 1] = False
        nxt = np.roll(obs, -1, axis=0)[keep]
        obs, act = obs[keep], act[keep]
        rew = None if rew is None else rew[keep]
        term = None if term is None else term[keep]
        lengths = lengths - 1
        lengths = lengths[lengths > 0]
        notes["import_alignment"] += "; no next_observations: last step of each episode dropped"
    return Raw(obs, act, nxt, lengths, rew, term, meta=meta, notes=notes)


# ------------------------------------------------------------------------------ import
def read(paths: list[Path], env_id: str) -> tuple[str, Raw]:
    fmt, files = detect(paths)
    if fmt == "paper":
        return fmt, read_paper(files[0], files[1], env_id)
    if fmt == "minari":
        return fmt, read_minari(files[0])
    return fmt, read_npz(files[0])


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def import_expert(paths: list[Path], env_id: str, root: Path = DEFAULT_ROOT,
                  expert_return: float | None = None, episodes: int | None = None,
                  force: bool = False, seed: int = 0,
                  progress=None) -> tuple[ExpertData, list[str]]:
    """Read, check and save demonstrations for env_id; returns the data and warning lines."""
    from soar_core.demos.collect import RANDOM_EPISODES, random_return, versions

    say = progress.phase if progress is not None else (lambda text: None)
    info = env_info(env_id)
    out = dataset_dir(env_id, root)
    if (out / "demos.npz").exists() and not force:
        raise SoarError(f"expert data for {env_id} already exists at {out}: pass --force to "
                        f"replace it")
    fmt, raw = read(paths, env_id)
    label = " ".join(str(p) for p in paths)
    n = len(raw.observations)
    arrays = {"observations": raw.observations, "actions": raw.actions,
              "next_observations": raw.next_observations, "episode_lengths": raw.episode_lengths,
              "rewards": raw.rewards if raw.rewards is not None else np.full(n, np.nan, np.float32),
              "terminated": raw.terminated if raw.terminated is not None else np.zeros(n, bool)}
    data = as_expert_data(arrays, {"env": env_id}, label)
    validate(data, label, info.obs_dim, info.act_dim)
    warn = list(raw.warnings)
    if raw.notes.get("minari_env") and raw.notes["minari_env"] != env_id:
        warn.append(f"{label} was recorded on {raw.notes['minari_env']}, imported as {env_id}")
    if episodes is not None:
        data = data.first(episodes)
        raw.first_actions = None if raw.first_actions is None else raw.first_actions[:episodes]

    meta: dict[str, Any] = {"env": env_id,
                            "source": f"imported ({fmt} format) by soar collect-experts --import",
                            "import_format": fmt, **raw.notes}
    # rewards: stored, else recomputed in the simulator (also checks the alignment)
    stored = raw.rewards is not None and np.isfinite(data.rewards).all()
    meta["rewards_source"] = "file" if stored else "unknown"
    estimate, estimate_std, estimate_source = None, None, None
    if stored:
        rets = data.episode_returns()
        estimate, estimate_std, estimate_source = float(rets.mean()), float(rets.std()), "rewards"
    mujoco = is_mujoco(env_id)
    if mujoco:
        say(f"replaying {data.steps:,} steps in the simulator to check the alignment")
    rep = replay(env_id, data.observations, data.actions, data.next_observations) if mujoco \
        else None
    if rep is not None:
        meta.update(replay_median_error=rep.median_error, replay_exact_fraction=rep.exact,
                    replay_close_fraction=rep.close, replay_hidden_positions=rep.hidden)
        if rep.close < 0.9:
            warn.append(f"only {rep.close:.0%} of the imported steps replay to their stored next "
                        f"state; the data may be misaligned or from another environment version")
        if not stored:
            data.rewards = rep.rewards
            meta["rewards_source"] = "replay"
            ends = np.cumsum(data.episode_lengths) - 1
            data.terminated = np.zeros(data.steps, bool)
            data.terminated[ends] = rep.terminated[ends]
            rets = data.episode_returns()
            if raw.first_actions is not None:
                rets = rets + first_step_rewards(rep, raw.first_actions)
                meta["replay_note"] = "episode returns include r_0 estimated from the noiseless " \
                                      "reset state"
            estimate, estimate_std = float(rets.mean()), float(rets.std())
            estimate_source = "replay"
    elif mujoco:
        warn.append(f"the imported steps do not replay to their stored next states in {env_id}; "
                    f"check the alignment and the environment version")
    file_return = _finite(raw.meta.get("expert_return"))
    if expert_return is not None:
        ret, std, source = float(expert_return), None, "argument"
    elif file_return is not None:
        ret, std, source = file_return, _finite(raw.meta.get("expert_return_std")), "file"
    elif estimate is not None:
        ret, std, source = estimate, estimate_std, estimate_source
    else:
        ret, std, source = None, None, "unknown"
    if estimate is not None and source != estimate_source:
        meta.update(expert_return_estimate=estimate, expert_return_estimate_std=estimate_std,
                    expert_return_estimate_source=estimate_source)
        if ret and abs(estimate - ret) > 0.05 * abs(ret) + 1.0:
            warn.append(f"the expert return {ret:.1f} ({source}) differs from the {estimate:.1f} "
                        f"estimated from the data ({estimate_source})")
    say(f"measuring the uniform-random policy over {RANDOM_EPISODES} episodes")
    rand_mean, rand_std = random_return(env_id, seed=seed)
    meta.update(expert_return=ret, expert_return_std=std, expert_return_source=source,
                expert_stochastic_return=_finite(raw.meta.get("expert_stochastic_return")),
                expert_stochastic_return_std=_finite(raw.meta.get("expert_stochastic_return_std")),
                random_return=rand_mean, random_return_std=rand_std,
                random_episodes=RANDOM_EPISODES, seed=seed, versions=versions(),
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    if raw.meta:
        meta["imported_meta"] = {k: v for k, v in raw.meta.items() if k != "versions"}
    data.meta = meta
    save_expert(data, env_id, root)
    return data, warn


# ------------------------------------------------------------------------------ export
def minari_id(env_id: str) -> str:
    return f"soar/{env_id.split('-')[0].lower()}/expert-v0"


def export_minari(data: ExpertData, env_id: str, out_dir: Path, force: bool = False) -> Path:
    """Write `data` as the Minari dataset `soar/<env>/expert-v0` under out_dir (a Minari root).

    Reference scores: ref_max_score = expert_return, ref_min_score = random_return; soar's
    meta.json is kept in the metadata as `soar_meta`, so importing it back loses nothing.
    """
    minari = _minari()
    from minari.data_collector import EpisodeBuffer

    dataset_id = minari_id(env_id)
    target = Path(out_dir) / dataset_id
    if target.exists():
        if not force:
            raise SoarError(f"a Minari dataset already exists at {target}: pass --force to "
                            f"replace it")
        shutil.rmtree(target)
    buffers = []
    for i, sl in enumerate(data.episode_slices()):
        term = data.terminated[sl]
        trunc = np.zeros_like(term)
        trunc[-1] = not term[-1]
        obs = np.concatenate([data.observations[sl], data.next_observations[sl][-1:]])
        buffers.append(EpisodeBuffer(id=i, observations=obs, actions=data.actions[sl],
                                     rewards=data.rewards[sl].astype(np.float64),
                                     terminations=term, truncations=trunc))
    meta = data.meta
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(out_dir).resolve())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = minari.create_dataset_from_buffers(
                dataset_id, buffers, env=make_env(env_id).spec,
                algorithm_name=str(meta.get("source", "soar")), author="soar",
                ref_max_score=_finite(meta.get("expert_return")),
                ref_min_score=_finite(meta.get("random_return")),
                data_format="arrow",  # pyarrow is a soar dependency already; hdf5 is not
                description=f"{env_id} demonstrations exported by soar from its expert data "
                            f"(expert_return_source {meta.get('expert_return_source')})")
            ds.storage.update_metadata({"soar_meta": meta})
    except SoarError:
        raise
    except Exception as e:  # noqa: BLE001
        raise SoarError(f"cannot write the Minari dataset {target} ({_first_line(e)})") from None
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
    return target
