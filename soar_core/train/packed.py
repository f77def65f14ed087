"""Seed packing (`soar run --seeds-per-job K`): K seeds of one configuration in one process.

Every SAC network is batched over seeds: the K actors are one `EnsembleMLP` of K members and the
K critic ensembles one of K * 2L members, so an update of K seeds is the same handful of batched
matmuls as an update of one (the hand-written SAC step of `sac.py`, with its seed axis K > 1).
What makes a seed a seed stays its own: its env, replay buffer, numpy RNG, method (reward net,
cost update), evaluation envs, and its torch random stream, drawn in the order a single run
draws it. Each seed is a `Trainer` (built, resumed and checkpointed exactly like a single run:
same files, same checkpoint format), whose SAC is a view of the packed one.

A packed seed starts from the very weights its single run would, and its numbers differ from that
run's only by the rounding of the batched kernels (`tests/test_packing.py`).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.config import RunConfig
from soar_core.data.experts import DEFAULT_ROOT
from soar_core.lazy import networks, no_grad, torch
from soar_core.learn.buffer import Batch
from soar_core.learn.sac import SAC
from soar_core.methods import parse_algo
from soar_core.train.loop import Diverged, Interrupted, Trainer, episode_seeds


class PackedSAC(SAC):
    """K seeds' `SAC`s as one: members are seed-major (seed k's critic pair j is pair k*L + j).

    Built from the seeds' own SAC objects (fresh or resumed), whose weights and Adam moments it
    takes over; `export(k)` writes seed k's part back into its SAC object, in the single-run
    layout, for a checkpoint. Adam is elementwise, so one Adam over the packed tensor is K
    Adams. `streams[k]` is seed k's torch generator for the noise of the hot path.
    """

    def __init__(self, sacs: list[SAC], streams: list[torch.Generator]):
        first = sacs[0]
        self.cfg, self.device, self.L, self.seeds = first.cfg, first.device, first.L, len(sacs)
        self.members, self.streams = sacs, streams
        obs_dim = first.actor.linears()[0].in_features
        act_dim = first.actor.head.out_features // 2
        K, cfg = self.seeds, self.cfg
        self.actor = networks.EnsembleMLP(K, obs_dim, cfg.hidden, 2 * act_dim).to(self.device)
        self.critic = networks.EnsembleMLP(2 * K * self.L, obs_dim + act_dim, cfg.hidden).to(self.device)
        self.target = networks.EnsembleMLP(2 * K * self.L, obs_dim + act_dim, cfg.hidden).to(self.device)
        self.target.requires_grad_(False)
        self.actor_flat = networks.flatten_parameters(self.actor)
        self.critic_flat = networks.flatten_parameters(self.critic)
        self.target_flat = networks.flatten_parameters(self.target).requires_grad_(False)
        self.actor_grad = torch.zeros_like(self.actor_flat)
        self.critic_grad = torch.zeros_like(self.critic_flat)
        self._actor_grads = networks.grad_views(self.actor, self.actor_grad)
        self._critic_grads = networks.grad_views(self.critic, self.critic_grad)
        self.actor_opt = torch.optim.Adam([self.actor_flat], **_adam_args(first.actor_opt))
        self.critic_opt = torch.optim.Adam([self.critic_flat], **_adam_args(first.critic_opt))
        self.bf16, self._low_buffers = first.bf16, {}
        self.act_scale, self.act_bias = first.act_scale, first.act_bias
        steps = {_adam_step(s.actor_opt) for s in sacs} | {_adam_step(s.critic_opt) for s in sacs}
        if len(steps) != 1:
            raise ValueError(f"the seeds' optimisers are at different steps {sorted(steps)}")
        self._transfer(to_packed=True)

    # ------------------------------------------------------------------ layout conversion
    def _pairs(self, k: int, what: str, packed: torch.Tensor, single: torch.Tensor
               ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """(view into the packed tensor, view into seed k's tensor) over the same numbers, for a
        network's parameters ("actor", "critic", "target") or anything laid out like them."""
        sac = self.members[k]
        if what == "actor":  # nn.Linear weight [out, in] + bias [out] -> [K, in, out], [K, 1, out]
            p = networks.grad_views(self.actor, packed)
            s = networks.grad_views(sac.actor, single)
            n = len(p) // 2
            for i in range(n):
                yield p[i][k], s[2 * i].t()
                yield p[n + i][k, 0], s[2 * i + 1]
            return
        net = self.critic if what == "critic" else self.target
        members = slice(2 * self.L * k, 2 * self.L * (k + 1))
        for pv, sv in zip(networks.grad_views(net, packed), networks.grad_views(getattr(sac, what), single),
                          strict=True):
            yield pv[members], sv

    def _transfer(self, to_packed: bool, only: int | None = None) -> None:
        """Copy parameters and Adam moments between the packed tensors and the seeds' SACs."""
        seeds = range(self.seeds) if only is None else [only]
        for what, opt_name in (("actor", "actor_opt"), ("critic", "critic_opt"),
                               ("target", None)):
            packed_flat = getattr(self, f"{what}_flat")
            packed_opt = getattr(self, opt_name) if opt_name else None
            for k in seeds:
                sac = self.members[k]
                single_flat = getattr(sac, f"{what}_flat")
                tensors = [(packed_flat.data, single_flat.data)]
                if packed_opt is not None:
                    tensors += _moment_pairs(packed_opt, packed_flat, getattr(sac, opt_name),
                                             single_flat, to_packed)
                for packed, single in tensors:
                    for pv, sv in self._pairs(k, what, packed, single):
                        (pv if to_packed else sv).copy_(sv if to_packed else pv)

    def export(self, k: int) -> dict[str, Any]:
        """Seed k's SAC state, in a single run's format (its checkpoint resumes either way)."""
        self._transfer(to_packed=False, only=k)
        return self.members[k].state_dict()

    # ----------------------------------------------------------- the seed axis of sac.py
    def _actor_forward(self, obs: torch.Tensor, low: list[torch.Tensor] | None):
        return self.actor.forward_cached(obs, low)

    def _actor_backward(self, inputs: list[torch.Tensor], d: torch.Tensor,
                        low: list[torch.Tensor] | None) -> None:
        self.actor.backward_cached(inputs, d, self._actor_grads, low, need_input=False)

    def _noise(self, shape: torch.Size) -> torch.Tensor:
        """Each seed's draws from its own stream, in the order its single run draws them."""
        return torch.stack([torch.randn(shape[1:], generator=g, device=self.device)
                            for g in self.streams])

    @no_grad
    def act_all(self, obs: np.ndarray) -> np.ndarray:
        """One stochastic action per seed for obs [K, d] (the policy phase): one forward."""
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(1)
        raw, _ = self.actor.forward_cached(o)
        mean, log_std = raw.chunk(2, dim=-1)
        std = log_std.clamp(networks.LOG_STD_MIN, networks.LOG_STD_MAX).exp()
        u = mean + std * self._noise(mean.shape)
        return (torch.tanh(u) * self.act_scale + self.act_bias)[:, 0].cpu().numpy()

    @no_grad
    def act_seed(self, k: int, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Seed k's policy on obs [n, d]; noise from the global RNG (the caller runs inside
        `PackedTrainer.stream(k)`, where the global RNG is seed k's stream)."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        n = len(self.actor.weights)
        for i, (w, b) in enumerate(zip(self.actor.weights, self.actor.biases, strict=True)):
            x = torch.addmm(b[k], x, w[k])
            if i < n - 1:
                x = x.relu_()
        mean, log_std = x.chunk(2, dim=-1)
        if not deterministic:
            std = log_std.clamp(networks.LOG_STD_MIN, networks.LOG_STD_MAX).exp()
            mean = mean + std * torch.randn_like(mean)
        return (torch.tanh(mean) * self.act_scale + self.act_bias).cpu().numpy()


def _adam_args(opt: torch.optim.Adam) -> dict[str, Any]:
    g = opt.param_groups[0]
    return {k: g[k] for k in ("lr", "betas", "eps", "fused")}


def _adam_step(opt: torch.optim.Adam) -> float:
    state = next(iter(opt.state.values()), None)
    return float(state["step"]) if state else 0.0


def _moment_pairs(packed_opt: torch.optim.Adam, packed_flat: torch.Tensor,
                  single_opt: torch.optim.Adam, single_flat: torch.Tensor,
                  to_packed: bool) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(packed, single) Adam moment tensors, creating the receiving side's state if needed;
    none while no step has been taken."""
    src_opt, src_flat = (single_opt, single_flat) if to_packed else (packed_opt, packed_flat)
    dst_opt, dst_flat = (packed_opt, packed_flat) if to_packed else (single_opt, single_flat)
    src = src_opt.state.get(src_flat)
    if not src:
        return []
    dst = dst_opt.state[dst_flat]
    if not dst:
        dst.update({"step": src["step"].clone(), "exp_avg": torch.zeros_like(dst_flat.data),
                    "exp_avg_sq": torch.zeros_like(dst_flat.data)})
    dst["step"].copy_(src["step"])
    packed, single = (dst, src) if to_packed else (src, dst)
    return [(packed["exp_avg"], single["exp_avg"]), (packed["exp_avg_sq"], single["exp_avg_sq"])]


class SeedSAC:
    """Seed k's view of a `PackedSAC`, where its `Trainer` keeps its SAC: the policy for its
    rollouts and evaluation, and its state for its checkpoint."""

    def __init__(self, packed: PackedSAC, k: int):
        self.packed, self.k = packed, k

    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        return self.packed.act_seed(self.k, obs, deterministic)

    def state_dict(self) -> dict[str, Any]:
        return self.packed.export(self.k)


class NotPackable(Exception):
    """The seeds cannot step together: they are at different points (e.g. one was resumed from
    an older checkpoint), or the method trains no SAC (BC). `runs.execute_packed` then runs
    them one after the other. `notes`: each seed's trainer notes, for its log."""

    notes: list[list[str]] | None = None


class PackedTrainer:
    """K `Trainer`s (one per seed, each with its run folder) stepped in lockstep."""

    def __init__(self, cfgs: list[RunConfig], run_dirs: list[Path | None],
                 expert_root: Path = DEFAULT_ROOT):
        base = [{**c.to_dict(), "seed": None} for c in cfgs]
        if any(b != base[0] for b in base) or len({c.seed for c in cfgs}) != len(cfgs):
            raise ValueError("a pack holds distinct seeds of one configuration")
        self.cfg = cfgs[0]
        if not parse_algo(self.cfg.algo).method.uses_sac:
            raise NotPackable(f"{self.cfg.algo} trains no SAC")
        if self.cfg.loop.absorbing:  # its buffer writes live in Trainer.policy_phase only
            raise NotPackable("absorbing states are not packed")
        if self.cfg.sac.ensemble != "independent":  # their passes have no seed axis
            raise NotPackable(f"the {self.cfg.sac.ensemble} ensemble is not packed")
        self.trainers: list[Trainer] = []
        self.streams: list[dict[str, torch.Generator]] = []
        for cfg, d in zip(cfgs, run_dirs, strict=True):
            t = Trainer(cfg, d, expert_root)  # seeds torch, builds (or resumes) like a single run
            self.trainers.append(t)
            self.streams.append(_capture_streams(t.device))
        points = {(len(t.rows), repr(t.partial and (t.partial["iteration"],
                                                    t.partial["steps_done"])))
                  for t in self.trainers}
        if len(points) != 1:
            e = NotPackable(f"the seeds are at different points: {sorted(points)}")
            e.notes = [t.notes for t in self.trainers]  # e.g. a corrupt checkpoint set aside
            raise e

        device = self.trainers[0].device
        self.sac = PackedSAC([t.sac for t in self.trainers],
                             [s[device.type] for s in self.streams])
        for k, t in enumerate(self.trainers):
            t.sac = SeedSAC(self.sac, k)  # type: ignore[assignment]
        self.failed: dict[int, str] = {}  # seed index -> why (a diverged seed stops recording)
        self.stop_reason: str | None = None
        self._stop_signal: int | None = None

    @property
    def stop_signal(self) -> int | None:
        return self._stop_signal

    @stop_signal.setter
    def stop_signal(self, signum: int | None) -> None:  # set by a signal handler: all seeds stop
        self._stop_signal = signum
        for t in self.trainers:
            t.stop_signal, t.stop_reason = signum, self.stop_reason

    @contextlib.contextmanager
    def stream(self, k: int) -> Iterator[None]:
        """Inside the block the global torch RNG is seed k's stream (the single-run code that
        draws from it, e.g. a method's cost update, runs unchanged), and is saved back after."""
        gens = self.streams[k]
        saved = {dev: _global_state(dev) for dev in gens}
        for dev, g in gens.items():
            _set_global_state(dev, g.get_state())
        try:
            yield
        finally:
            for dev, g in gens.items():
                g.set_state(_global_state(dev))
                _set_global_state(dev, saved[dev])

    # --------------------------------------------------------------------------- phases
    def policy_phase(self, n_steps: int, it: int) -> list[dict[str, float]]:
        """`Trainer.policy_phase` for every seed at once: one packed action per step, each
        seed's own env step and buffer, then one packed SAC update of K minibatch sets."""
        ts, K = self.trainers, len(self.trainers)
        cfg, L, B = self.cfg, self.cfg.sac.critics, self.cfg.sac.batch_size
        start, sums, n_updates = 0, {}, 0
        first = ts[0].partial
        if first is not None and first["iteration"] == it:
            start, n_updates = first["steps_done"], first["n_updates"]
            sums = {name: torch.stack([t.partial["sums"][name] for t in ts])
                    for name in first["sums"]}
        for t in ts:
            t.partial = None
        obs = [t.env.reset(seed=episode_seeds(t.rng, 1)[0])[0] for t in ts]
        for i in range(start, n_steps):
            warm = ts[0].buffer.size < cfg.loop.start_steps
            acts = None if warm else self.sac.act_all(np.stack(obs))
            for k, t in enumerate(ts):
                if warm or k in self.failed:
                    act = t.rng.uniform(t.low, t.high).astype(np.float32)
                else:
                    act = acts[k]
                nxt, rew, term, trunc, _ = t.env.step(act)
                t.buffer.add(obs[k], act, rew, nxt, term)
                obs[k] = nxt
                if term or trunc:
                    obs[k], _ = t.env.reset(seed=episode_seeds(t.rng, 1)[0])
                t.env_steps_total += 1
            if ts[0].buffer.size >= cfg.loop.update_after:
                batches, actor_obs = [], []
                for t in ts:
                    idx = t.buffer.sample_index(t.rng, L + 1, B)
                    batches.append(t.method.critic_batch(t.buffer, idx[:L]))
                    actor_obs.append(t.method.actor_obs(t.buffer, idx[L]))
                batch = Batch(*(torch.cat(field) for field in zip(*batches, strict=True)))
                for name, v in self.sac.update_seeds(batch, torch.stack(actor_obs)).items():
                    sums[name] = sums[name] + v if name in sums else v
                n_updates += 1
            if self.stop_signal is not None:
                for k, t in enumerate(ts):
                    with self.stream(k):
                        t.checkpoint(t.wall(), partial={
                            "iteration": it, "steps_done": i + 1, "n_updates": n_updates,
                            "sums": {name: v[k].clone() for name, v in sums.items()}})
                raise Interrupted(self.stop_signal, f"iteration {it + 1}, step {i + 1}/{n_steps}")
        means = {name: (v / max(n_updates, 1)).tolist() for name, v in sums.items()}
        return [{name: vals[k] for name, vals in means.items()} for k in range(K)]

    def run(self, on_failed: Callable[[int, Exception], None] | None = None,
            on_iteration: Callable[[int, dict[str, Any]], None] | None = None
            ) -> list[pd.DataFrame | None]:
        """Iterate every seed to the budget; returns each seed's curve (None for a seed that
        failed: `on_failed(k, error)` is told, and the others go on)."""
        cfg, ts = self.cfg, self.trainers
        now = time.perf_counter()
        for t in ts:
            t._t0, t.last_checkpoint = now - t.wall_before, time.monotonic()
        for it in range(len(ts[0].rows), cfg.iterations):
            diags = self.policy_phase(cfg.iteration_steps_at(it), it)
            stopped = None
            for k, t in enumerate(ts):
                if k in self.failed:
                    continue
                try:
                    with self.stream(k):
                        row = t.end_iteration(it, diags[k])
                except Interrupted as e:  # checkpointed; the other seeds checkpoint too
                    stopped = e
                    continue
                except Diverged as e:
                    self.failed[k] = str(e)
                    if on_failed is not None:
                        on_failed(k, e)
                    continue
                if on_iteration is not None:
                    on_iteration(k, row)
            if stopped is not None:
                raise stopped
            if len(self.failed) == len(ts):
                break
        for k, t in enumerate(ts):
            if k not in self.failed:
                t.finish()
        return [None if k in self.failed else pd.DataFrame(t.rows) for k, t in enumerate(ts)]


def _global_state(device: str) -> torch.Tensor:
    return torch.cuda.get_rng_state() if device == "cuda" else torch.get_rng_state()


def _set_global_state(device: str, state: torch.Tensor) -> None:
    if device == "cuda":
        torch.cuda.set_rng_state(state)
    else:
        torch.set_rng_state(state)


def _capture_streams(device: torch.device) -> dict[str, torch.Generator]:
    """Generators holding the global RNG state(s) now: where a single run's stream stands after
    its Trainer was built (and possibly resumed)."""
    devices = ["cpu"] + (["cuda"] if device.type == "cuda" else [])
    out = {}
    for dev in devices:
        g = torch.Generator(device=dev)
        g.set_state(_global_state(dev))
        out[dev] = g
    return out
