"""The one training loop every method shares (algorithms.md section 1, paper Alg. 1 / Alg. 6).

    repeat: policy phase (env steps with one SAC update each, critics on the learned reward)
            -> fresh agent rollouts -> the method's cost update -> evaluation on the true reward

Seeded once per run. Every iteration appends one row to the learning curve; every few iterations
the complete state (networks, optimisers, buffer, RNGs, rows) is checkpointed at the iteration
boundary, so a resumed run continues exactly where an uninterrupted one would be (an expert's
carry, which has no buffer, is the one inexact resume: collect.py).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.config import RunConfig
from soar_core.data.envs import action_bounds, env_info, make_env
from soar_core.data.episodes import Episodes
from soar_core.data.experts import DEFAULT_ROOT, load_expert
from soar_core.data.results import append_log, write_curve
from soar_core.errors import SoarError
from soar_core.files import atomic_torch_save
from soar_core.lazy import torch
from soar_core.learn import absorbing
from soar_core.learn.buffer import ReplayBuffer
from soar_core.learn.rollout import run_episodes
from soar_core.learn.sac import SAC
from soar_core.methods import parse_algo
from soar_core.methods.base import Context, Method
from soar_core.train.agents import agent_state, save_agent

CHECKPOINT = "checkpoint.pt"
LOSS_COLUMNS = ("critic_loss", "actor_loss", "q_mean", "q_std", "cost_loss", "reward_expert",
                "reward_agent")  # diagnostics shown in log.txt's iteration lines


class Diverged(SoarError):
    """A loss became NaN or infinite: the run stops, is marked failed, and is not done."""


class Interrupted(Exception):
    """A stop was requested (a signal): the run's state is checkpointed at `where`."""

    def __init__(self, signum: int, where: str):
        super().__init__(f"signal {signum} at {where}")
        self.signum, self.where = signum, where


def select_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def episode_seeds(rng: np.random.Generator, n: int) -> list[int]:
    return [int(s) for s in rng.integers(0, 2**31 - 1, size=n)]


class Trainer:
    """Holds a run's state; `run()` drives the iterations. Built once, resumable from disk."""

    def __init__(self, cfg: RunConfig, run_dir: Path | None = None, expert_root: Path = DEFAULT_ROOT):
        self.cfg, self.run_dir = cfg, run_dir
        info = env_info(cfg.env)
        algo = parse_algo(cfg.algo)
        torch.manual_seed(cfg.seed)
        train_ss, eval_ss = np.random.SeedSequence(cfg.seed).spawn(2)
        self.rng, self.eval_rng = np.random.default_rng(train_ss), np.random.default_rng(eval_ss)
        self.device = select_device(cfg.device)
        # Adam's second moments of rarely-active weights decay into subnormal floats, which
        # x86 CPUs process ~50x slower (Adam's step went from 0.1 to 0.6 ms in a Hopper run);
        # flushing them to zero changes nothing measurable (they are < 1.2e-38 against eps 1e-8)
        torch.set_flush_denormal(True)
        self.env = make_env(cfg.env)
        self.low, self.high = action_bounds(self.env)
        n_envs = max(cfg.loop.rollouts, cfg.loop.eval_episodes)
        self.envs = [make_env(cfg.env) for _ in range(n_envs)]
        # absorbing states (`loop.absorbing`): every observation the learner sees gets a flag
        self.absorbing = cfg.loop.absorbing
        obs_dim = info.obs_dim + 1 if self.absorbing else info.obs_dim
        expert = None
        if algo.method.needs_expert:
            expert = load_expert(cfg.env, expert_root, info.obs_dim, info.act_dim).first(cfg.experts)
            if self.absorbing:
                expert = absorbing.pad(expert, cfg.loop.horizon)
        ctx = Context(cfg.env, obs_dim, info.act_dim, self.low, self.high, cfg.loop.horizon,
                      self.device, self.rng, expert, cfg.critic_reward)
        self.method: Method = algo.method(ctx, algo.method.Config(**cfg.method))
        self.sac = SAC(obs_dim, info.act_dim, self.low, self.high, cfg.sac, self.device) \
            if algo.method.uses_sac else None
        # a termination adds one absorbing transition, so at most two per env step
        capacity = max(1, min(cfg.sac.buffer_size, cfg.steps * (2 if self.absorbing else 1)))
        self.buffer = ReplayBuffer(obs_dim, info.act_dim, capacity, self.device)
        self.rows: list[dict[str, Any]] = []
        self.env_steps_total = 0
        self.wall_before = 0.0  # seconds spent before the last resume
        self.notes: list[str] = []  # what happened on the way in (e.g. a corrupt checkpoint)
        self.stop_signal: int | None = None  # set by a signal handler: checkpoint and stop
        self.stop_reason: str | None = None  # why, when it was not a signal (logged)
        self.partial: dict[str, Any] | None = None  # progress inside an iteration, from a resume
        # steps at which a resume found no replay buffer (an expert's carry, collect.py): from
        # there the buffer refills with the policy's own actions, never uniform-random ones
        self.buffer_dropped_at: list[int] = []
        self.on_checkpoint: Callable[[dict[str, Any]], None] | None = None  # after each save
        self._t0 = time.perf_counter()
        self.last_checkpoint = time.monotonic()
        # the rows' other writers (--tensorboard, --wandb), made on the first row; False: failed
        self._writers: dict[str, Any] = {}
        if not self.resume():
            self.pretrain_diag = self.method.pretrain()
        # where this attempt started, for the steps/s and ETA of the log's iteration lines
        self._rows_at_start = len(self.rows)
        self._step_at_start = self.rows[-1]["step"] if self.rows else 0

    # ----------------------------------------------------------------------------- phases
    def policy_phase(self, n_steps: int, it: int | None = None) -> dict[str, float]:
        """n_steps env steps with the stochastic policy, one SAC update per step.

        A stop request (`self.stop_signal`, set by a signal handler) is honoured between two
        steps: the state there is checkpointed with the iteration's progress and `Interrupted`
        raised. A resumed run continues that iteration from the next step (with a fresh episode).
        """
        cfg, L, B = self.cfg, self.cfg.sac.critics, self.cfg.sac.batch_size
        start, sums, n_updates = 0, {}, 0
        if self.partial is not None and self.partial["iteration"] == it:
            start, sums, n_updates = (self.partial["steps_done"], dict(self.partial["sums"]),
                                      self.partial["n_updates"])
        self.partial = None
        obs, _ = self.env.reset(seed=episode_seeds(self.rng, 1)[0])
        for i in range(start, n_steps):
            if self.buffer.size < cfg.loop.start_steps and not self.buffer_dropped_at:
                act = self.rng.uniform(self.low, self.high).astype(np.float32)
            else:
                act = self.act(obs[None], deterministic=False)[0]
            nxt, rew, term, trunc, _ = self.env.step(act)
            if self.absorbing:
                absorbing.store(self.buffer, obs, act, rew, nxt, term)
            else:
                self.buffer.add(obs, act, rew, nxt, term)
            obs = nxt
            if term or trunc:
                obs, _ = self.env.reset(seed=episode_seeds(self.rng, 1)[0])
            if self.buffer.size >= cfg.loop.update_after:
                idx = self.buffer.sample_index(self.rng, L + 1, B)  # L critic batches + 1 actor batch
                batch = self.method.critic_batch(self.buffer, idx[:L])
                actor_obs = self.method.actor_obs(self.buffer, idx[L])
                for k, v in self.sac.update(batch, actor_obs).items():
                    sums[k] = sums[k] + v if k in sums else v
                n_updates += 1
            self.env_steps_total += 1
            if self.stop_signal is not None and it is not None and self.run_dir is not None:
                self.checkpoint(self.wall(), partial={"iteration": it, "steps_done": i + 1,
                                                      "sums": sums, "n_updates": n_updates})
                raise Interrupted(self.stop_signal, f"iteration {it + 1}, step {i + 1}/{n_steps}")
        return {k: (v / n_updates).item() for k, v in sums.items()}

    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """The learner's policy: SAC's actor, or the method's own (BC trains no SAC)."""
        if self.absorbing:
            obs = absorbing.augment(obs)
        return (self.sac or self.method).act(obs, deterministic)

    def evaluate(self) -> tuple[Episodes, Episodes]:
        """The paper's evaluation on the true reward: deterministic, then stochastic episodes."""
        n = self.cfg.loop.eval_episodes
        return self.episodes(n, True, self.eval_rng), self.episodes(n, False, self.eval_rng)

    def episodes(self, n: int, deterministic: bool, rng: np.random.Generator) -> Episodes:
        return run_episodes(self.envs[:n], lambda o: self.act(o, deterministic), episode_seeds(rng, n),
                            self.cfg.loop.horizon)

    # ------------------------------------------------------------------------------- loop
    def wall(self) -> float:
        """Seconds this run has trained, over all its attempts."""
        return time.perf_counter() - self._t0

    def run(self, on_iteration: Callable[[dict[str, Any]], None] | None = None) -> pd.DataFrame:
        """Iterate to the budget. Checkpoints at iteration boundaries every `checkpoint_every`
        iterations or `checkpoint_minutes` minutes, whichever comes first, and when a stop is
        requested (then raises `Interrupted`)."""
        cfg = self.cfg
        self._t0 = time.perf_counter() - self.wall_before
        self.last_checkpoint = time.monotonic()
        for it in range(len(self.rows), cfg.iterations):
            n_steps = cfg.iteration_steps_at(it)
            diag = self.policy_phase(n_steps, it) if self.sac is not None else {}
            row = self.end_iteration(it, diag)
            if on_iteration is not None:
                on_iteration(row)
        self.finish()
        return pd.DataFrame(self.rows)

    def finish(self) -> None:
        """Done: the agent is kept (agent.pt), the checkpoint (buffer and all) removed."""
        if self.run_dir is not None:
            save_agent(self.run_dir, agent_state(self.cfg, self.sac, self.method, self.rows[-1]))
            (self.run_dir / CHECKPOINT).unlink(missing_ok=True)
        for writer in self._writers.values():
            if writer:
                with contextlib.suppress(Exception):  # bookkeeping never fails a finished run
                    writer.finish()

    def end_iteration(self, it: int, diag: dict[str, float]) -> dict[str, Any]:
        """What follows the policy phase: fresh rollouts and the cost update, the evaluation,
        the curve's row, and a checkpoint when one is due (a packed job calls it per seed)."""
        cfg = self.cfg
        if self.method.needs_rollouts:
            agent = self.episodes(cfg.loop.rollouts, False, self.rng)
            self.env_steps_total += agent.steps
            if self.absorbing:  # the falls continue in s_a to T (absorbing.pad)
                agent = absorbing.pad(agent, cfg.loop.horizon)
            diag |= self.method.update(agent)
            diag |= self.method.after_update(agent)
        det, sto = self.evaluate()
        bad = sorted(k for k, v in diag.items() if not math.isfinite(v))
        if bad:  # stop, keep the rows before it, never count as done
            raise Diverged(f"diverged at iteration {it + 1}: {', '.join(bad)} "
                           f"{'is' if len(bad) == 1 else 'are'} not finite")
        row = self.make_row(it, det, sto, diag, self.wall())
        self.rows.append(row)
        if self.run_dir is not None:
            write_curve(self.run_dir, self.rows)
            append_log(self.run_dir, self.progress_line(row))
            if cfg.loop.tensorboard or cfg.loop.wandb:
                self.bookkeeping(row)
            if cfg.loop.keep_best and row["det_return"] > max(
                    (r["det_return"] for r in self.rows[:-1]), default=-math.inf):
                save_agent(self.run_dir, agent_state(cfg, self.sac, self.method, row), best=True)
            due = ((it + 1) % cfg.loop.checkpoint_every == 0
                   or time.monotonic() - self.last_checkpoint >= 60 * cfg.loop.checkpoint_minutes
                   or self.stop_signal is not None)
            if due and it + 1 < cfg.iterations:
                self.checkpoint(self.wall())
                self.last_checkpoint = time.monotonic()
                if self.stop_signal is not None:
                    raise Interrupted(self.stop_signal, f"the end of iteration {it + 1}")
        return row

    def bookkeeping(self, row: dict[str, Any]) -> None:
        """The row to each writer asked for (`soar_core.train.tracking`: TensorBoard, W&B), each made on
        the first row. A writer that fails is one warning in the log and is dropped for this
        attempt: bookkeeping never fails training, and the curve stays the source of truth."""
        from soar_core.train import tracking
        wanted = {"TensorBoard": (self.cfg.loop.tensorboard, tracking.TensorBoardRun),
                  "W&B": (self.cfg.loop.wandb, tracking.WandbRun)}
        for name, (on, make) in wanted.items():
            writer = self._writers.get(name)
            if not on or writer is False:
                continue
            try:
                if writer is None:
                    writer = self._writers[name] = make(self.cfg, self.run_dir)
                writer.log(row)
            except Exception as e:  # noqa: BLE001 - an OS error, no network, a dead thread...
                append_log(self.run_dir, f"warning: {name} not written ({type(e).__name__}: "
                                         f"{str(e).splitlines()[0][:200] if str(e) else ''}); "
                                         f"the curve is unaffected and training goes on")
                with contextlib.suppress(Exception):
                    if writer:
                        writer.finish()
                self._writers[name] = False

    def progress_line(self, row: dict[str, Any]) -> str:
        """log.txt's line for a finished iteration: where the run is, how fast, its losses."""
        cfg, n = self.cfg, len(self.rows)
        attempt_rows = n - self._rows_at_start
        spent = self.wall() - self.wall_before
        rate = (row["step"] - self._step_at_start) / spent if spent > 0 else float("nan")
        left = (cfg.iterations - n) * spent / attempt_rows if attempt_rows else float("nan")
        eta = time.strftime("%H:%M:%S", time.gmtime(left)) if math.isfinite(left) else "?"
        if math.isfinite(left) and left >= 86400:
            eta = f"{left / 86400:.1f} days"
        losses = " ".join(f"{k} {row[k]:.4g}" for k in LOSS_COLUMNS if k in row)
        return (f"iteration {n}/{cfg.iterations} step {row['step']}: det {row['det_return']:.1f} "
                f"sto {row['sto_return']:.1f}, {rate:.0f} steps/s, ETA {eta}; {losses}")

    def make_row(self, it: int, det: Episodes, sto: Episodes, diag: dict[str, float],
                 wall: float) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "env": cfg.env, "algo": cfg.algo, "base_algo": cfg.base_algo, "soar": cfg.soar,
            "critics": cfg.sac.critics, "clip": float(cfg.sac.sigma), "seed": cfg.seed,
            "experts": cfg.experts, "critic_reward": cfg.critic_reward,
            "precision": cfg.sac.precision, "ensemble": cfg.sac.ensemble, "run_id": cfg.run_id(),
            "iteration": it + 1,
            "step": min((it + 1) * cfg.loop.iteration_steps, cfg.steps),
            "env_steps_total": self.env_steps_total,
            "det_return": float(det.returns.mean()), "det_return_std": float(det.returns.std()),
            "sto_return": float(sto.returns.mean()), "sto_return_std": float(sto.returns.std()),
            "det_length": float(det.episode_lengths.mean()), "wall_time_s": wall,
            **{k: float(v) for k, v in diag.items()},
        }

    # ------------------------------------------------------------------------- checkpoint
    def checkpoint(self, wall: float, partial: dict[str, Any] | None = None) -> None:
        state = {
            "run_id": self.cfg.run_id(), "rows": self.rows, "wall": wall, "partial": partial,
            "env_steps_total": self.env_steps_total,
            "sac": self.sac.state_dict() if self.sac else None, "method": self.method.state_dict(),
            "buffer": self.buffer.state_dict(), "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "rng": self.rng.bit_generator.state, "eval_rng": self.eval_rng.bit_generator.state,
            "buffer_dropped_at": self.buffer_dropped_at,
        }
        atomic_torch_save(state, self.run_dir / CHECKPOINT)
        if self.on_checkpoint is not None:
            self.on_checkpoint(state)

    def resume(self) -> bool:
        """Load run_dir's checkpoint if there is one. An unreadable one is kept aside (named in
        `self.notes`, which `runs.execute` logs) and the run starts over: a damaged file never
        fails a run forever. `weights_only=True`: a results folder cannot run code."""
        path = None if self.run_dir is None else self.run_dir / CHECKPOINT
        if path is None or not path.exists():
            return False
        try:
            state = torch.load(path, map_location=self.device, weights_only=True)
            if not isinstance(state, dict) or not {"rows", "buffer", "rng"} <= set(state):
                raise ValueError("not a soar checkpoint")
        except Exception as e:  # noqa: BLE001 (truncated zip, pickle error, foreign file...)
            aside = path.with_name(f"{CHECKPOINT}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
            path.replace(aside)
            self.notes.append(f"checkpoint {path} is unreadable ({type(e).__name__}: "
                              f"{str(e).splitlines()[0][:200] if str(e) else ''}); kept as "
                              f"{aside.name}, starting over")
            return False
        rows = state.get("rows") or [{}]  # checkpoints from before "run_id" was stored
        if state.get("run_id", rows[-1].get("run_id")) != self.cfg.run_id():
            raise SoarError(f"checkpoint {path} belongs to another configuration; remove it or "
                            f"use another folder")
        self.rows, self.env_steps_total = state["rows"], state["env_steps_total"]
        self.partial = state.get("partial")
        self.wall_before = state["wall"]
        if self.sac is not None:
            self.sac.load_state_dict(state["sac"])
        self.method.load_state_dict(state["method"])
        self.buffer_dropped_at = list(state.get("buffer_dropped_at", []))
        if state["buffer"] is None:  # a carry: the state less its buffer (collect.py)
            step = checkpoint_step(state)
            self.buffer_dropped_at.append(step)
            self.notes.append(f"resumed at step {step:,} without a replay buffer (a carry)")
        else:
            self.buffer.load_state_dict(state["buffer"])
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        self.rng.bit_generator.state = state["rng"]
        self.eval_rng.bit_generator.state = state["eval_rng"]
        return True


def checkpoint_step(state: dict[str, Any]) -> int:
    """The policy-phase steps a checkpoint had done (into its unfinished iteration, if any)."""
    last = state["rows"][-1] if state["rows"] else {}
    return int(last.get("step", 0)) + (state["partial"]["steps_done"] if state.get("partial") else 0)


def train(cfg: RunConfig, run_dir: Path | None = None, expert_root: Path = DEFAULT_ROOT,
          on_iteration: Callable[[dict[str, Any]], None] | None = None) -> pd.DataFrame:
    """Run (or resume) one configuration; returns its learning curve."""
    return Trainer(cfg, run_dir, expert_root).run(on_iteration)
