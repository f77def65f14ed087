"""Training experts: plain SAC (L = 1) on the true reward, then mean-action demonstrations.

Paper settings by default (algorithms.md section 5): lr 1e-3, alpha 0.2, batch 100, random
actions first, the env table's `expert_steps` (1M for Hopper, 3M for the other MuJoCo tasks),
64 episodes rolled out with the mean action. The metadata records what normalisation needs
(deterministic and stochastic expert return, uniform-random return over >= 100 episodes) and
how the data was made.

Training lives in `<root>/<env>/training/`: `config.json` (the configuration and its id),
`checkpoint.pt` (written every few iterations by the Trainer; a re-run of the same command
resumes from it), `curve.parquet`, and once training is over `final.pt` (the trained SAC, so a
re-run with `--force` re-rolls the demonstrations without retraining) and `actor.pt`. A re-run
with another configuration (other `--steps` or `--seed`) is refused with the difference spelled
out, never silently mixed with the old training.

The training folder is too large to commit (the replay buffer: about 3 GB for Humanoid at 1M
steps), so every checkpoint also writes `<root>/<env>/carry.pt`, the same state less its
buffer (a few MB), with `carry.json` saying where it is: a training that one machine or
session cannot finish is committed as its carry, and the same command elsewhere continues
from it when there is no checkpoint. That resume is not exact: the buffer refills from the
policy's own actions (never uniform-random ones) before updates restart, and the metadata
lists the steps where it happened (`train_buffer_restarts`). The carry is removed once the
dataset is saved.
"""

from __future__ import annotations

import json
import os
import platform
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import soar_core
from soar_core.config import RunConfig
from soar_core.data.envs import action_bounds, env_info, make_env
from soar_core.data.episodes import Episodes
from soar_core.data.experts import CARRY, CARRY_INFO, DEFAULT_ROOT, ExpertData, dataset_dir, save_expert
from soar_core.data.results import write_status
from soar_core.errors import SoarError
from soar_core.files import atomic_torch_save, atomic_write_text
from soar_core.hyperparams import EXPERT_EVAL_EPISODES, EXPERT_RANDOM_EPISODES, env_hyperparams
from soar_core.lazy import torch
from soar_core.learn.rollout import run_episodes
from soar_core.report.reference import PAPER_EXPERT_RETURNS
from soar_core.runs.resolve import resolve
from soar_core.train.loop import CHECKPOINT, Trainer, checkpoint_step

RANDOM_EPISODES = 100  # episodes of the uniform-random policy behind `random_return`
TRAIN_DIR, TRAIN_CONFIG, FINAL = "training", "config.json", "final.pt"


def expert_steps(env_id: str) -> int:
    """SAC training steps of an expert: the paper's, from the env's table."""
    return env_hyperparams(env_id).expert_steps


class Progress:
    """What a collection reports as it goes; the CLI draws it, the default ignores it."""

    def training(self, env_id: str, iterations: int, done: int, steps: int) -> None:
        """Training starts (done > 0: resumed from a checkpoint; done == iterations: reused)."""

    def iteration(self, row: dict[str, Any]) -> None:
        """One training iteration finished (row: iteration, step, det_return, ...)."""

    def phase(self, text: str) -> None:
        """A slower step after training (rollouts, random-policy return, ...)."""


def random_return(env_id: str, episodes: int = RANDOM_EPISODES,
                  seed: int = 0) -> tuple[float, float]:
    """Mean and std return of a uniform-random policy: the 0 of D4RL-style normalisation."""
    envs = [make_env(env_id) for _ in range(10)]
    low, high = action_bounds(envs[0])
    rng = np.random.default_rng(seed)

    def policy(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(len(obs), len(low)))

    horizon = envs[0].spec.max_episode_steps
    batches = [[seed * 100_000 + b * 10 + i for i in range(10)] for b in range(-(-episodes // 10))]
    rets = np.concatenate([run_episodes(envs, policy, s, horizon).returns for s in batches])
    return float(rets.mean()), float(rets.std())


def versions() -> dict[str, str]:
    out = {"soar": soar_core.__version__, "torch": torch.__version__,
           "gymnasium": gymnasium.__version__, "numpy": np.__version__,
           "python": platform.python_version()}
    for name in ("mujoco", "minari"):
        try:
            out[name] = __import__(name).__version__
        except Exception:  # noqa: BLE001 (optional packages)
            pass
    return out


def expert_config(env_id: str, steps: int | None = None, seed: int = 0,
                  loop: dict[str, Any] | None = None) -> RunConfig:
    """The SAC configuration an expert trains with (`loop` overrides are for tests)."""
    cfg = resolve("sac", env_id, seed, steps or expert_steps(env_id))
    cfg.loop.eval_episodes = EXPERT_EVAL_EPISODES  # the saved returns come from `episodes`
    # the spec's 10 random episodes (10 x T uniform steps) before any update
    cfg.loop.start_steps = cfg.loop.update_after = EXPERT_RANDOM_EPISODES * cfg.loop.horizon
    for k, v in (loop or {}).items():
        setattr(cfg.loop, k, v)
    return cfg


def _differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, f"{prefix}{k}.")
        elif a != b and k != "device":
            out.append(f"{prefix}{k} {a} there, {b} now")
    return out


def _check_training_dir(work: Path, cfg: RunConfig) -> None:
    """Refuse to resume (or reuse) training made with another configuration."""
    sidecar = work / TRAIN_CONFIG
    state = [p.name for p in (work / CHECKPOINT, work / FINAL) if p.exists()]
    if sidecar.exists() and state:
        try:
            old = json.loads(sidecar.read_text())
        except (json.JSONDecodeError, OSError):
            old = {}
        if old.get("run_id") != cfg.run_id():
            new = json.loads(json.dumps(cfg.to_dict(), default=str))
            diff = _differences(old.get("config", {}), new) or ["unknown difference"]
            raise SoarError(f"expert training in {work} ({', '.join(state)}) was made with another "
                            f"configuration ({'; '.join(diff[:3])}): re-run with the same --steps "
                            f"and --seed to resume it, or delete {work} to start over")
    work.mkdir(parents=True, exist_ok=True)
    atomic_write_text(sidecar, json.dumps({"run_id": cfg.run_id(), "config": cfg.to_dict()},
                                          indent=2, default=str))


def save_carry(checkpoint: dict[str, Any], out: Path) -> None:
    """carry.pt (the checkpoint less its replay buffer) and carry.json (where it is, for
    `soar list` and the collect-experts plan, which read no torch file) in the dataset folder."""
    atomic_torch_save({**checkpoint, "buffer": None}, out / CARRY)
    last = checkpoint["rows"][-1] if checkpoint["rows"] else {}
    info = {"run_id": checkpoint["run_id"], "step": checkpoint_step(checkpoint),
            "det_return": last.get("det_return"), "wall_time_s": checkpoint["wall"],
            "buffer_restarts": checkpoint.get("buffer_dropped_at", []),
            "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    atomic_write_text(out / CARRY_INFO, json.dumps(info, indent=2))


def _adopt_carry(work: Path, cfg: RunConfig, progress: Progress) -> None:
    """Continue from the committed carry when this machine has no checkpoint or final state
    (a carry of another configuration is left alone, with a note)."""
    carry = work.parent / CARRY
    if not carry.exists() or (work / CHECKPOINT).exists() or (work / FINAL).exists():
        return
    try:
        state = torch.load(carry, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 (a damaged file must not stop a fresh training)
        progress.phase(f"{carry} is unreadable ({type(e).__name__}): not used")
        return
    if state.get("run_id") != cfg.run_id():
        progress.phase(f"{carry} is of another configuration (other --steps or --seed): not used")
        return
    atomic_torch_save(state, work / CHECKPOINT)


class GateReached(Exception):
    """Raised from a training's iteration callback: its demonstrations pass `--until`."""


def train_expert(cfg: RunConfig, work: Path, progress: Progress | None = None,
                 on_iteration: Callable[[Trainer, dict[str, Any]], None] | None = None) -> Trainer:
    """Train (or resume, or reuse a finished training of) `cfg` in `work`. `on_iteration` may
    end the training early by raising `GateReached` (after a checkpoint: it can resume)."""
    progress = progress or Progress()
    _check_training_dir(work, cfg)
    _adopt_carry(work, cfg, progress)
    try:
        trainer = Trainer(cfg, work)
    except SoarError as e:  # a checkpoint from before config.json existed, of another config
        raise SoarError(f"{e} (expert training of {cfg.env} with --steps {cfg.steps} --seed "
                        f"{cfg.seed})") from None
    final = work / FINAL
    if final.exists():
        state = torch.load(final, map_location=trainer.device, weights_only=False)
        if state.get("run_id") == cfg.run_id():
            trainer.sac.load_state_dict(state["sac"])
            trainer.rows = state["rows"]
            progress.training(cfg.env, cfg.iterations, cfg.iterations, cfg.steps)
            return trainer
    for note in trainer.notes:
        progress.phase(note)
    trainer.on_checkpoint = lambda state: save_carry(state, work.parent)
    progress.training(cfg.env, cfg.iterations, len(trainer.rows), cfg.steps)
    # a status like a run's, so `soar status OUT/ENV` shows the training as running
    info = {"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()}
    write_status(work, "running", **info)

    def each(row: dict[str, Any]) -> None:
        progress.iteration(row)
        if on_iteration is not None:
            on_iteration(trainer, row)

    try:
        trainer.run(each)
    except GateReached as e:
        write_status(work, "pending", stopped=f"{e}; the same command without --until resumes",
                     **info)
        return trainer
    except BaseException as e:
        write_status(work, "pending" if isinstance(e, KeyboardInterrupt) else "failed",
                     error=f"{type(e).__name__}: {e}"[:300], **info)
        raise
    write_status(work, "done", rows=len(trainer.rows), finished=time.time(), **info)
    atomic_torch_save({"run_id": cfg.run_id(), "sac": trainer.sac.state_dict(),
                       "rows": trainer.rows}, final)
    torch.save(trainer.sac.actor.state_dict(), work / "actor.pt")
    return trainer


def collect_expert(env_id: str, steps: int | None = None, episodes: int = 64, seed: int = 0,
                   root: Path = DEFAULT_ROOT, force: bool = False,
                   progress: Progress | None = None,
                   loop: dict[str, Any] | None = None,
                   from_checkpoint: bool = False, until: float | None = None) -> ExpertData:
    """Train SAC on env_id's reward, roll out `episodes` mean-action demonstrations, save them.

    Training checkpoints under `<root>/<env>/training/`, so an interrupted collection resumes.
    `from_checkpoint` stops early instead: the demonstrations come from the latest checkpoint
    of an unfinished training, and the metadata records the steps it had actually trained.
    `until` stops early once the demonstrations pass a gate: whenever an iteration's evaluation
    comes within 5% of `until`, the `episodes` mean-action episodes are rolled out (the training's
    random streams untouched) and, if their mean return reaches `until` with every episode
    running the full T steps, the training checkpoints and stops there, and those are saved.
    """
    progress = progress or Progress()
    out = dataset_dir(env_id, root)
    if (out / "demos.npz").exists() and not force:
        raise SoarError(f"expert data for {env_id} already exists at {out}: pass --force to "
                        f"replace it")
    if episodes <= 0:
        raise SoarError(f"episodes must be positive, got {episodes}")
    cfg = expert_config(env_id, steps, seed, loop)
    progress.env = env_id  # named in its lines even when no training is reported first
    if from_checkpoint:
        _check_training_dir(out / TRAIN_DIR, cfg)
        _adopt_carry(out / TRAIN_DIR, cfg, progress)
        trainer = Trainer(cfg, out / TRAIN_DIR)
        if not trainer.rows:
            raise SoarError(f"no training checkpoint of this configuration in {out / TRAIN_DIR}")
    else:
        gate = None if until is None else _gate(until, episodes, seed, progress)
        trainer = train_expert(cfg, out / TRAIN_DIR, progress, gate)
    n = episodes
    trainer.envs += [make_env(env_id) for _ in range(max(0, n - len(trainer.envs)))]
    rng = np.random.default_rng(seed + 12345)
    progress.phase(f"rolling out {n} deterministic and {n} stochastic episodes")
    det: Episodes = trainer.episodes(n, True, rng)
    sto: Episodes = trainer.episodes(n, False, rng)
    progress.phase(f"measuring the uniform-random policy over {RANDOM_EPISODES} episodes")
    rand_mean, rand_std = random_return(env_id, seed=seed)
    last = trainer.rows[-1] if trainer.rows else {}
    meta = {
        "env": env_id, "expert_return": float(det.returns.mean()),
        "expert_return_std": float(det.returns.std()),
        "expert_return_source": "rollouts",
        "expert_stochastic_return": float(sto.returns.mean()),
        "expert_stochastic_return_std": float(sto.returns.std()),
        "random_return": rand_mean, "random_return_std": rand_std,
        "random_episodes": RANDOM_EPISODES,
        "source": "soar collect-experts: SAC (one critic pair) on the true reward, mean-action "
                  "rollouts",
        "train_steps": int(last.get("step", cfg.steps)), "train_steps_planned": cfg.steps,
        # the gate the training stopped at (None: it ran its budget, or stopped otherwise)
        "train_until": until if until is not None and not from_checkpoint
        and int(last.get("step", cfg.steps)) < cfg.steps else None,
        "train_random_steps": cfg.loop.start_steps, "train_updates_after": cfg.loop.update_after,
        "train_config_id": cfg.run_id(),
        "train_final_eval_return": last.get("det_return"),
        "horizon": cfg.loop.horizon, "seed": seed, "versions": versions(),
        # a demonstration that falls before T teaches falling: gates check every episode is full
        "min_episode_length": int(det.episode_lengths.min()),
        "episodes_full_length": int((det.episode_lengths == cfg.loop.horizon).sum()),
        "train_wall_time_s": last.get("wall_time_s"),
        # steps where the training resumed from a carry, its replay buffer restarted empty
        "train_buffer_restarts": trainer.buffer_dropped_at,
        "paper_expert_return": PAPER_EXPERT_RETURNS.get(env_id),  # its 64-episode det return
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    data = ExpertData(det.observations, det.actions, det.next_observations, det.rewards,
                      det.terminated, det.episode_lengths, meta)
    save_expert(data, env_id, root)
    for name in (CARRY, CARRY_INFO):  # the training folder keeps the full state
        (out / name).unlink(missing_ok=True)
    return data


def _gate(until: float, episodes: int, seed: int,
          progress: Progress) -> Callable[[Trainer, dict[str, Any]], None]:
    """The `until` check of `collect_expert`: the same rollouts it saves (same env seeds)."""

    def check(trainer: Trainer, row: dict[str, Any]) -> None:
        if row["det_return"] < until - 0.05 * abs(until):
            return
        trainer.envs += [make_env(trainer.cfg.env)
                         for _ in range(max(0, episodes - len(trainer.envs)))]
        det = trainer.episodes(episodes, True, np.random.default_rng(seed + 12345))
        ret, full = float(det.returns.mean()), int((det.episode_lengths ==
                                                    trainer.cfg.loop.horizon).sum())
        progress.phase(f"--until {until:g}: {episodes} demonstrations at step {row['step']:,} "
                       f"return {ret:.1f}, {full} of {episodes} full length")
        if ret >= until and full == episodes:
            trainer.checkpoint(trainer.wall())
            raise GateReached(f"--until {until:g} reached at step {row['step']:,} ({ret:.1f})")

    return check


class RichProgress(Progress):
    """A live bar (iterations, step, latest return) on a terminal; one line per event otherwise."""

    def __init__(self, console):
        self.console, self.bar, self.task = console, None, None
        self.env, self.iterations, self.steps = "", 0, 0

    def training(self, env_id: str, iterations: int, done: int, steps: int) -> None:
        self.env, self.iterations, self.steps = env_id, iterations, steps
        if done >= iterations:
            self.console.print(f"{env_id}: training already finished ({steps:,} steps); reusing it")
            return
        what = f"resuming at iteration {done}/{iterations}" if done else \
            f"training SAC for {steps:,} steps ({iterations} iterations)"
        self.console.print(f"{env_id}: {what}")
        if self.console.is_terminal:
            from rich import progress as rp

            self.bar = rp.Progress(rp.TextColumn("{task.description}"), rp.BarColumn(),
                                   rp.MofNCompleteColumn(),
                                   rp.TextColumn("step {task.fields[step]}"),
                                   rp.TextColumn("return {task.fields[ret]}"),
                                   rp.TimeElapsedColumn(), rp.TimeRemainingColumn(),
                                   console=self.console)
            first = min(steps, done * steps // iterations)
            self.task = self.bar.add_task(env_id, total=iterations, completed=done,
                                          step=f"{first:,}/{steps:,}", ret="-")
            self.bar.start()

    def iteration(self, row: dict[str, Any]) -> None:
        step, ret, it = int(row["step"]), float(row["det_return"]), int(row["iteration"])
        if self.bar is not None:
            self.bar.update(self.task, completed=it, step=f"{step:,}/{self.steps:,}",
                            ret=f"{ret:.1f}")
        else:
            self.console.print(f"  {self.env} iteration {it}/{self.iterations} step "
                               f"{step:,}/{self.steps:,}: return {ret:.1f}")

    def phase(self, text: str) -> None:
        self.close()
        self.console.print(f"  {self.env or 'import'}: {text}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def collect_from_run(run_dir: Path, episodes: int = 64, seed: int = 0, root: Path = DEFAULT_ROOT,
                     force: bool = False, best: bool = False,
                     progress: Progress | None = None) -> ExpertData:
    """Demonstrations from any finished run's kept agent (`soar run --algos sac`, or an
    imitation run): `episodes` mean-action episodes with their true returns, stochastic ones for
    the stochastic score, and the random policy's return, in soar's expert format."""
    from soar_core.train.agents import load_agent, rebuild

    progress = progress or Progress()
    state = load_agent(run_dir, best)
    env_id = state["env"]
    out = dataset_dir(env_id, root)
    if (out / "demos.npz").exists() and not force:
        raise SoarError(f"expert data for {env_id} already exists at {out}: pass --force to "
                        f"replace it")
    agent = rebuild(state, root)
    info = env_info(env_id)
    envs = [make_env(env_id) for _ in range(episodes)]
    rng = np.random.default_rng(seed + 12345)
    progress.env = env_id
    progress.phase(f"rolling out {episodes} deterministic and {episodes} stochastic episodes of "
                   f"{state['algo']} from {Path(run_dir).name}")
    det = run_episodes(envs, lambda o: agent.policy(o, True),
                       [int(s) for s in rng.integers(0, 2**31 - 1, episodes)], info.horizon)
    sto = run_episodes(envs, lambda o: agent.policy(o, False),
                       [int(s) for s in rng.integers(0, 2**31 - 1, episodes)], info.horizon)
    progress.phase(f"measuring the uniform-random policy over {RANDOM_EPISODES} episodes")
    rand_mean, rand_std = random_return(env_id, seed=seed)
    meta = {
        "env": env_id, "expert_return": float(det.returns.mean()),
        "expert_return_std": float(det.returns.std()), "expert_return_source": "rollouts",
        "expert_stochastic_return": float(sto.returns.mean()),
        "expert_stochastic_return_std": float(sto.returns.std()),
        "random_return": rand_mean, "random_return_std": rand_std,
        "random_episodes": RANDOM_EPISODES,
        "source": f"soar collect-experts --from-run: the kept {'best' if best else 'final'} agent "
                  f"of a {state['algo']} run, mean-action rollouts",
        "from_run": str(Path(run_dir).resolve()),
        "train_steps": state["step"], "train_final_eval_return": state["det_return"],
        "horizon": info.horizon, "seed": seed, "versions": versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    data = ExpertData(det.observations, det.actions, det.next_observations, det.rewards,
                      det.terminated, det.episode_lengths, meta)
    save_expert(data, env_id, root)
    return data
