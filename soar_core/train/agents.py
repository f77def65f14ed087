"""Kept agents: what a finished run leaves to evaluate, watch, or turn into demonstrations.

Every finished run folder keeps `agent.pt` (and, with `--keep-best`, `agent_best.pt`, the agent
at its best deterministic evaluation): a `torch.save`d dict of plain tensors and values, loadable
with `weights_only=True`:

    format      1
    env, algo   the run's env id and algorithm name (e.g. "ml-irl+soar")
    obs_dim, act_dim
    config      the run's whole resolved configuration (RunConfig.to_dict())
    iteration, step, det_return   where the agent was taken, and its evaluation there
    actor       SAC's TanhGaussianActor state dict (None for BC, whose policy is in `method`)
    method      the method's state dict: the learned reward or discriminator, CSIL's prior...

A few hundred kB: no replay buffer, no critics (the checkpoint, removed at the end, has those).
`rebuild` turns it back into a policy and, where the method learns one, its reward.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from soar_core.config import RunConfig
from soar_core.data.envs import action_bounds, env_info, make_env
from soar_core.data.episodes import Episodes
from soar_core.data.experts import DEFAULT_ROOT, load_expert
from soar_core.errors import SoarError, UsageError
from soar_core.files import atomic_path, atomic_torch_save
from soar_core.lazy import networks, torch
from soar_core.learn import absorbing
from soar_core.learn.rollout import run_episodes
from soar_core.methods import parse_algo
from soar_core.methods.base import Context, Method

AGENT, BEST = "agent.pt", "agent_best.pt"
FORMAT = 1


def agent_state(cfg: RunConfig, sac: Any, method: Method, row: dict[str, Any]) -> dict[str, Any]:
    info = env_info(cfg.env)
    return {"format": FORMAT, "env": cfg.env, "algo": cfg.algo, "obs_dim": info.obs_dim,
            "act_dim": info.act_dim, "config": cfg.to_dict(), "iteration": int(row["iteration"]),
            "step": int(row["step"]), "det_return": float(row["det_return"]),
            "actor": None if sac is None else sac.state_dict()["actor"],
            "method": method.state_dict()}


def save_agent(run_dir: Path, state: dict[str, Any], best: bool = False) -> Path:
    path = run_dir / (BEST if best else AGENT)
    atomic_torch_save(state, path)
    return path


def load_agent(run_dir: Path, best: bool = False) -> dict[str, Any]:
    path = Path(run_dir) / (BEST if best else AGENT)
    if not path.exists():
        hint = " (the run was not started with --keep-best)" if best else \
            " (runs keep their agent once they finish)"
        raise SoarError(f"no {path.name} in {run_dir}{hint}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 (truncated file, not a torch file...)
        raise SoarError(f"{path} is unreadable ({type(e).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise SoarError(f"{path} is not a soar agent (format {FORMAT})")
    return state


@dataclasses.dataclass
class Agent:
    """A rebuilt agent: its policy, and its learned reward when the method has one."""

    env: str
    algo: str
    policy: Callable[[np.ndarray, bool], np.ndarray]  # (obs [n, d], deterministic) -> actions
    reward: Callable[[Episodes], np.ndarray] | None  # per-episode learned return, or None
    reward_note: str = ""  # why there is no learned return


def rebuild(state: dict[str, Any], expert_root: Path = DEFAULT_ROOT) -> Agent:
    """Policy (and learned reward) of a kept agent, on the CPU."""
    cfg = RunConfig.from_dict(state["config"])
    info, device = env_info(cfg.env), torch.device("cpu")
    obs_dim = info.obs_dim + 1 if cfg.loop.absorbing else info.obs_dim  # absorbing.py's flag
    low, high = action_bounds(make_env(cfg.env))
    algo = parse_algo(cfg.algo)
    method, note = None, ""
    if algo.method.imitation:
        expert = None
        if algo.method.needs_expert:
            try:
                expert = load_expert(cfg.env, expert_root, info.obs_dim, info.act_dim
                                     ).first(cfg.experts)
                if cfg.loop.absorbing:
                    expert = absorbing.pad(expert, cfg.loop.horizon)
            except SoarError as e:
                if state["actor"] is None:  # BC acts through its method
                    raise SoarError(f"{cfg.algo} needs its expert data to rebuild: {e}") from None
                note = f"no learned return: {e}"
        if expert is not None or not algo.method.needs_expert:
            ctx = Context(cfg.env, obs_dim, info.act_dim, low, high, cfg.loop.horizon,
                          device, np.random.default_rng(0), expert, cfg.critic_reward)
            method = algo.method(ctx, algo.method.Config(**cfg.method))
            method.load_state_dict(state["method"])
    else:
        note = "no learned return: trained on the true reward"
    if state["actor"] is not None:
        actor = networks.TanhGaussianActor(obs_dim, info.act_dim, cfg.sac.hidden, low, high)
        actor.load_state_dict(state["actor"])

        def policy(obs: np.ndarray, deterministic: bool) -> np.ndarray:
            if cfg.loop.absorbing:
                obs = absorbing.augment(obs)
            return actor.act(torch.as_tensor(obs, dtype=torch.float32), deterministic).numpy()
    else:
        policy = method.act  # type: ignore[union-attr]
    reward = None
    if method is not None and algo.method.learns_reward:
        reward = _episode_reward(method, cfg.loop.horizon if cfg.loop.absorbing else None)
    elif method is not None:
        note = f"no learned return: {algo.method.name} learns no reward"
    return Agent(cfg.env, cfg.algo, policy, reward, note)


def _episode_reward(method: Method, pad_to: int | None = None) -> Callable[[Episodes], np.ndarray]:
    """Per-episode learned return; with absorbing states (pad_to = T) a fall continues in s_a
    to T, as the method's own reward step sees it."""
    def per_episode(ep: Episodes) -> np.ndarray:
        if pad_to is not None:
            ep = absorbing.pad(ep, pad_to)
        with torch.no_grad():
            r = method.reward(*(torch.as_tensor(x, dtype=torch.float32) for x in
                                (ep.observations, ep.actions, ep.next_observations)))
        r = r.reshape(-1).numpy().astype(np.float64)
        ends = np.cumsum(ep.episode_lengths)
        return np.add.reduceat(r, ends - ep.episode_lengths)
    return per_episode


def evaluate(agent: Agent, episodes: int, deterministic: bool, seed: int) -> dict[str, Any]:
    """The agent's return on the true reward over `episodes` episodes (and its learned one)."""
    info = env_info(agent.env)
    envs = [make_env(agent.env) for _ in range(episodes)]
    seeds = [int(s) for s in np.random.default_rng(seed).integers(0, 2**31 - 1, episodes)]
    ep = run_episodes(envs, lambda o: agent.policy(o, deterministic), seeds, info.horizon)
    out: dict[str, Any] = {"returns": ep.returns.tolist(), "lengths": ep.episode_lengths.tolist(),
                           "mean": float(ep.returns.mean()), "std": float(ep.returns.std())}
    if agent.reward is not None:
        learned = agent.reward(ep)
        out |= {"learned_returns": learned.tolist(), "learned_mean": float(learned.mean())}
    return out


def video_env(env_id: str, size: tuple[int, int] = (480, 360)) -> Any:
    """An env of `env_id` that renders rgb_array frames, with its first frame drawn: made before
    any episode runs, so that an env that cannot render here fails first, in one line. MuJoCo
    envs render offscreen at `size` (EGL where no display is set); others (Pendulum-v1) through
    their own rgb_array render, at their own size."""
    os.environ.setdefault("MUJOCO_GL", "egl" if not os.environ.get("DISPLAY") else "glfw")
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise SoarError("--video needs imageio-ffmpeg: pip install 'soar[video]'") from None
    import gymnasium as gym

    info = env_info(env_id)
    try:
        try:
            env = gym.make(env_id, render_mode="rgb_array", max_episode_steps=info.horizon,
                           width=size[0], height=size[1])
        except TypeError:  # not a MuJoCo env: no width/height, its own frame size
            env = gym.make(env_id, render_mode="rgb_array", max_episode_steps=info.horizon)
        env.reset(seed=0)
        frame = env.render()
    except Exception as e:  # noqa: BLE001 - a missing renderer (pygame, EGL) or display
        text = " ".join(str(e).split())[:200] or type(e).__name__
        raise UsageError(f"--video: {env_id} does not render here ({text})") from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise UsageError(f"--video: {env_id} gives no rgb_array frames")
    return env


def check_video_path(path: Path) -> None:
    """The video can be written where asked, checked before any episode runs."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UsageError(f"--video {path}: no folder {folder}")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"--video {path}: the folder {folder} is not writable")


def record_video(agent: Agent, path: Path, deterministic: bool = True, seed: int = 0,
                 max_steps: int | None = None, size: tuple[int, int] = (480, 360),
                 env: Any = None) -> int:
    """One episode rendered to an mp4 (in `env`, from `video_env`, made here if not given);
    returns the number of frames. Needs `pip install soar[video]` (imageio-ffmpeg)."""
    import imageio_ffmpeg

    info = env_info(agent.env)
    env = env if env is not None else video_env(agent.env, size)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    for _ in range(max_steps or info.horizon):
        act = np.clip(agent.policy(np.asarray(obs, np.float32)[None], deterministic)[0],
                      env.action_space.low, env.action_space.high)
        obs, _, term, trunc, _ = env.step(act)
        frames.append(env.render())
        if term or trunc:
            break
    env.close()
    fps = int(env.metadata.get("render_fps", 30))
    height, width = frames[0].shape[:2]
    with atomic_path(path, suffix=".mp4") as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=fps, quality=7,
                                             macro_block_size=8, ffmpeg_log_level="error")
        writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f))
        writer.close()
    return len(frames)
