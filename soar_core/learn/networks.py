"""Networks: a plain MLP, a batched ensemble of MLPs and SAC's tanh-Gaussian actor.

The ensemble stores the weights of all its members stacked ([M, in, out]) and evaluates them with
one batched matmul per layer, so 2L critics cost about as much Python overhead as 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, act: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(in_dim, h), act()]
        in_dim = h
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def flatten_parameters(module: nn.Module) -> nn.Parameter:
    """Re-home every parameter of `module` in one contiguous tensor, returned as a Parameter
    (the module's own parameters become views of it): an optimiser step or a Polyak average is
    then one fused op over one tensor instead of one per layer. Call after `.to(device)`."""
    named = list(module.named_parameters())
    flat = nn.Parameter(torch.cat([p.detach().reshape(-1) for _, p in named]))
    offset = 0
    for name, p in named:
        *path, attr = name.split(".")
        owner = module.get_submodule(".".join(path)) if path else module
        view = nn.Parameter(flat.data[offset:offset + p.numel()].view_as(p),
                            requires_grad=p.requires_grad)
        if isinstance(owner, nn.ParameterList):
            owner[int(attr)] = view
        else:
            setattr(owner, attr, view)
        offset += p.numel()
    return flat


def grad_views(module: nn.Module, flat: torch.Tensor) -> list[torch.Tensor]:
    """Views of `flat` (a gradient buffer the size of the module's parameters) shaped like each
    parameter, in `module.parameters()` order: hand-written backward passes write into them."""
    out, offset = [], 0
    for p in module.parameters():
        out.append(flat[offset:offset + p.numel()].view_as(p))
        offset += p.numel()
    return out


def _bf16(x: torch.Tensor) -> torch.Tensor:
    return x if x.dtype == torch.bfloat16 else x.bfloat16()


def _f32(x: torch.Tensor) -> torch.Tensor:
    return x if x.dtype == torch.float32 else x.float()


LN_EPS = 1e-5  # nn.LayerNorm's


def relu_backward(d: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """d where the ReLU's output h is positive, else 0 (autograd's own kernel for it)."""
    return torch.ops.aten.threshold_backward(d, h, 0.0)


class EnsembleMLP(nn.Module):
    """M independent MLPs with stacked weights; input [M, B, in] -> output [M, B, out].

    Each member is initialised like `nn.Linear` (uniform +-1/sqrt(fan_in)), independently, so the
    members differ only by their random initialisation and by the data they are trained on.
    """

    def __init__(self, members: int, in_dim: int, hidden: Sequence[int], out_dim: int = 1):
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.members = members
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(dims[:-1], dims[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(members, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(members, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """`detach=True` evaluates with frozen weights (the actor's loss must not move the critics)."""
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if detach:
                w, b = w.detach(), b.detach()
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = F.relu(x)
        return x

    # Hand-written passes for SAC's hot loop (no autograd graph; `tests/test_speed.py` checks
    # them against autograd). `low`: bf16 copies of the parameters (in `parameters()` order);
    # with it the hidden layers run in bfloat16 (activations too), the output layer in fp32.
    def forward_cached(self, x: torch.Tensor, low: list[torch.Tensor] | None = None
                       ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Output [M, B, out] and the input of every layer (post-ReLU), for `backward_cached`."""
        n, inputs = len(self.weights), []
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if i == n - 1:
                x = _f32(x)
                inputs.append(x)
                x = torch.baddbmm(b, x, w)
                continue
            inputs.append(x)
            if low is not None:
                x = torch.baddbmm(low[n + i], _bf16(x), low[i]).relu_()
            else:
                x = torch.baddbmm(b, x, w).relu_()
        return x, inputs

    def backward_cached(self, inputs: list[torch.Tensor], d: torch.Tensor,
                        grads: list[torch.Tensor] | None, low: list[torch.Tensor] | None = None,
                        need_input: bool = True) -> torch.Tensor | None:
        """Backpropagate d = dL/dout [M, B, out]; writes dL/dW, dL/db into `grads` (views laid
        out like `parameters()`: weights then biases) unless None; returns dL/dinput (None
        without `need_input`)."""
        n = len(self.weights)
        for i in reversed(range(n)):
            h = inputs[i]
            if i == n - 1 or low is None:
                h, w = _f32(h), self.weights[i]
            else:
                h, d, w = _bf16(h), _bf16(d), low[i]
            if grads is not None and d.dtype == torch.float32:
                torch.bmm(h.transpose(1, 2), d, out=grads[i])
                torch.sum(d, 1, keepdim=True, out=grads[n + i])
            elif grads is not None:  # bf16 product, fp32 gradient
                grads[i].copy_(torch.bmm(h.transpose(1, 2), d))
                grads[n + i].copy_(d.sum(1, keepdim=True, dtype=torch.float32))
            if i == 0 and not need_input:
                return None
            d = torch.bmm(d, w.detach().transpose(1, 2))
            if i > 0:
                d = relu_backward(d, inputs[i] if d.dtype == inputs[i].dtype else h)
        return _f32(d)


class DropoutPair(nn.Module):
    """DroQ's critic pair (Hiraoka et al., ICLR 2022): each hidden layer is Linear, Dropout,
    LayerNorm, ReLU; the output layer is Linear. The two twins have stacked weights [2, in, out].

    `pairs(x)` evaluates it as L members: x [n, B, in] (n = L, or 1 for one input shared by
    all members) -> [L, 2, B]. Member j is the pair's j-th stochastic forward pass: dropout is on
    in every pass (online, target and in the actor's loss), with a mask drawn per element, so
    each member has its own mask and their spread is the pair's Monte Carlo dropout uncertainty.
    """

    def __init__(self, members: int, in_dim: int, hidden: Sequence[int], rate: float):
        super().__init__()
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"the dropout rate must be in [0, 1), got {rate}")
        self.members, self.rate = members, rate
        dims = [in_dim, *hidden, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        self.norm_weights, self.norm_biases = nn.ParameterList(), nn.ParameterList()
        for fan_in, fan_out in zip(dims[:-1], dims[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's initialisation, each twin its own
            self.weights.append(nn.Parameter(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(2, 1, fan_out).uniform_(-bound, bound)))
        for h in hidden:  # nn.LayerNorm's affine part, per twin
            self.norm_weights.append(nn.Parameter(torch.ones(2, 1, h)))
            self.norm_biases.append(nn.Parameter(torch.zeros(2, 1, h)))

    def pairs(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """`detach=True` evaluates with frozen weights (the actor's loss must not move them)."""
        h = self._rows(x)
        n = len(self.weights)
        for i in range(n):
            w, b = self.weights[i], self.biases[i]
            if detach:
                w, b = w.detach(), b.detach()
            h = torch.baddbmm(b, h, w)
            if i == n - 1:
                break
            g, beta = self.norm_weights[i], self.norm_biases[i]
            if detach:
                g, beta = g.detach(), beta.detach()
            h = h * self._mask(h)  # dropout, always on
            h = F.relu(F.layer_norm(h, h.shape[-1:], eps=LN_EPS) * g + beta)
        return h.view(2, self.members, -1).transpose(0, 1).contiguous()  # [L, 2, B]

    def _rows(self, x: torch.Tensor) -> torch.Tensor:
        """x [n, B, in] as the twins' batches [2, L * B, in]: the members share the pair's
        weights, so they are rows of one batch (member j's are rows j * B to (j + 1) * B)."""
        L, B = self.members, x.shape[1]
        return x.expand(L, B, x.shape[-1]).reshape(1, L * B, -1).expand(2, -1, -1)

    def _mask(self, like: torch.Tensor) -> torch.Tensor:
        """A fresh dropout mask shaped like `like`: each element kept w.p. 1 - rate and scaled
        by 1 / (1 - rate) (F.dropout's), the dropped ones drawn by `bernoulli_positions`. Both
        passes draw through here in the same order, so `pairs` and `forward_cached` see the
        same masks from the same random state."""
        mask = torch.full_like(like, 1.0 / (1.0 - self.rate))
        if self.rate > 0:
            mask.view(-1)[bernoulli_positions(mask.numel(), self.rate, like.device)] = 0.0
        return mask

    # Hand-written passes for SAC's update (no autograd graph; tests/test_ensembles.py checks
    # them against `pairs` differentiated by autograd): the same layers, every value kept.
    def forward_cached(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, list[tuple]]]:
        """`pairs(x)` [L, 2, B] (fresh masks), and what `backward_cached` needs: x's rows (L,
        or 1 for one input for every member) and each layer's input, mask and normalisation."""
        h = self._rows(x)
        cache: list[tuple] = []
        n = len(self.weights)
        for i in range(n):
            z = torch.baddbmm(self.biases[i].detach(), h, self.weights[i].detach())
            if i == n - 1:
                cache.append((h,))
                q = z.view(2, self.members, -1).transpose(0, 1).contiguous()
                return q, (x.shape[0], cache)
            m = self._mask(z)
            zd = z.mul_(m)  # dropped out
            normed, mean, rstd = torch.native_layer_norm(zd, z.shape[-1:], None, None, LN_EPS)
            a = torch.addcmul(self.norm_biases[i].detach(), normed,
                              self.norm_weights[i].detach()).relu_()
            cache.append((h, m, zd, mean, rstd, normed, a))
            h = a
        raise AssertionError("unreachable: the output layer returns")

    def backward_cached(self, cached: tuple[int, list[tuple]], dq: torch.Tensor,
                        grads: list[torch.Tensor] | None) -> torch.Tensor | None:
        """Backpropagate dq = dL/dQ [L, 2, B]: writes every parameter's gradient into `grads`
        (views in `parameters()` order: weights, biases, norm weights, norm biases; the L
        members share them, so their rows add) or, with grads None, returns dL/dx ([L, B, in],
        or [1, B, in] for an input shared by the members)."""
        rows, cache = cached
        n, L = len(self.weights), self.members
        d = dq.transpose(0, 1).reshape(2, -1, 1)  # [2, L * B, 1]
        for i in reversed(range(n)):
            h = cache[i][0]
            if i < n - 1:
                _, m, zd, mean, rstd, normed, a = cache[i]
                d = relu_backward(d, a)
                if grads is not None:
                    torch.sum(d * normed, 1, keepdim=True, out=grads[2 * n + i])
                    torch.sum(d, 1, keepdim=True, out=grads[3 * n - 1 + i])
                d = torch.ops.aten.native_layer_norm_backward(  # the normalisation's own kernel
                    d * self.norm_weights[i].detach(), zd, zd.shape[-1:], mean, rstd, None, None,
                    [True, False, False])[0].mul_(m)
            if grads is not None:
                torch.bmm(h.transpose(1, 2), d, out=grads[i])
                torch.sum(d, 1, keepdim=True, out=grads[n + i])
                if i == 0:
                    return None
            d = torch.bmm(d, self.weights[i].detach().transpose(1, 2))
        dx = d.sum(0).view(L, -1, d.shape[-1])  # the twins read the same x
        return dx if rows == L else dx.sum(0, keepdim=True)  # shaped like x


def bernoulli_positions(n: int, p: float, device: torch.device,
                        chunk: int | None = None) -> torch.Tensor:
    """The indices i < n at which n iid Bernoulli(p) draws succeed, found as the running sum of
    geometric gaps: about n p random numbers instead of n (for DroQ's rate 0.01, a hundredth;
    drawing a mask element by element cost a fifth of an update). Exact, not an approximation:
    the gaps between an iid Bernoulli sequence's successes are iid Geometric(p)."""
    k = chunk or int(n * p + 6 * math.sqrt(n * p) + 16)  # almost always enough at once
    pos = torch.empty(k, dtype=torch.float64, device=device).geometric_(p).cumsum_(0) - 1
    for _ in range(n + 1):  # each round moves on by k positions at least (every gap is >= 1)
        if pos[-1].item() >= n:
            return pos[pos < n].long()
        more = torch.empty(k, dtype=torch.float64, device=device).geometric_(p).cumsum_(0)
        pos = torch.cat([pos, pos[-1] + more])  # more successes than drawn for: go on
    raise RuntimeError(f"bernoulli_positions: {n + 1} rounds did not pass position {n}")


class SharedTrunkEnsemble(nn.Module):
    """One trunk (every hidden layer, ReLU) and 2L linear heads; heads 2j and 2j+1 are pair j's
    twins. `pairs(x)`: x [n, B, in] (n = L: row j is pair j's own minibatch; n = 1: one input
    for all pairs) -> [L, 2, B]. The trunk sees each row once; pair j's heads read row j's
    features only."""

    def __init__(self, members: int, in_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.members = members
        self.trunk = mlp(in_dim, hidden[:-1], hidden[-1])
        bound = 1.0 / math.sqrt(hidden[-1])
        self.head_weight = nn.Parameter(torch.empty(2 * members, hidden[-1], 1).uniform_(-bound, bound))
        self.head_bias = nn.Parameter(torch.empty(2 * members, 1, 1).uniform_(-bound, bound))

    def pairs(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """`detach=True` evaluates with frozen weights (the actor's loss must not move them)."""
        h = x
        for layer in self.trunk:
            if isinstance(layer, nn.Linear):
                w, b = layer.weight, layer.bias
                h = F.linear(h, w.detach(), b.detach()) if detach else F.linear(h, w, b)
            else:
                h = layer(h)
        h = F.relu(h)
        w, b = self.head_weight, self.head_bias
        if detach:
            w, b = w.detach(), b.detach()
        h = h.expand(self.members, *h.shape[1:]).repeat_interleave(2, dim=0)  # [2L, B, h]
        return torch.baddbmm(b, h, w).view(self.members, 2, -1)

    # Hand-written passes for SAC's update (no autograd graph; tests/test_ensembles.py checks
    # them against `pairs` differentiated by autograd).
    def forward_cached(self, x: torch.Tensor
                       ) -> tuple[torch.Tensor, tuple[list[torch.Tensor], torch.Tensor]]:
        """`pairs(x)` [L, 2, B], and every trunk layer's input plus the features, and the heads'
        input (the features per head [2L, B, h])."""
        inputs, h = [], x
        for lin in self.trunk[::2]:  # Linear, ReLU, ..., Linear: each Linear then a ReLU
            inputs.append(h)
            h = F.linear(h, lin.weight.detach(), lin.bias.detach()).relu_()
        inputs.append(h)  # the features [n, B, h]
        heads_in = h.expand(self.members, *h.shape[1:]).repeat_interleave(2, dim=0)
        q = torch.baddbmm(self.head_bias.detach(), heads_in, self.head_weight.detach())
        return q.view(self.members, 2, -1), (inputs, heads_in)

    def backward_cached(self, cached: tuple[list[torch.Tensor], torch.Tensor], dq: torch.Tensor,
                        grads: list[torch.Tensor] | None) -> torch.Tensor | None:
        """Backpropagate dq = dL/dQ [L, 2, B]: writes the gradients into `grads` (views in
        `parameters()` order: the heads' weight and bias, the module's own, then the trunk's
        weight and bias per layer) or, with grads None, returns dL/dx (shaped like x: [L, B,
        in], or [1, B, in] when one input is every pair's)."""
        inputs, heads_in = cached
        L, feats = self.members, inputs[-1]
        d = dq.reshape(2 * L, -1, 1)
        if grads is not None:
            torch.bmm(heads_in.transpose(1, 2), d, out=grads[0])
            torch.sum(d, 1, keepdim=True, out=grads[1])
        d = torch.bmm(d, self.head_weight.detach().transpose(1, 2)).view(L, 2, *feats.shape[1:])
        d = d.sum(1) if feats.shape[0] == L else d.sum((0, 1)).unsqueeze(0)  # per input row
        linears = list(self.trunk[::2])
        for i in reversed(range(len(linears))):
            d = relu_backward(d, inputs[i + 1])
            if grads is not None:
                x = inputs[i].reshape(-1, inputs[i].shape[-1])
                torch.mm(d.reshape(-1, d.shape[-1]).t(), x, out=grads[2 + 2 * i])
                torch.sum(d.reshape(-1, d.shape[-1]), 0, out=grads[3 + 2 * i])
                if i == 0:
                    return None
            d = d @ linears[i].weight.detach()
        return d


def critic_ensemble(kind: str, pairs: int, in_dim: int, hidden: Sequence[int],
                    dropout: float) -> nn.Module:
    """The critics of SAC's `sac.ensemble`: "independent" (2L MLPs, `EnsembleMLP`), "dropout"
    (`DropoutPair` as L members) or "shared" (`SharedTrunkEnsemble`)."""
    if kind == "independent":
        return EnsembleMLP(2 * pairs, in_dim, hidden)
    if kind == "dropout":
        return DropoutPair(pairs, in_dim, hidden, dropout)
    if kind == "shared":
        return SharedTrunkEnsemble(pairs, in_dim, hidden)
    raise ValueError(f"unknown ensemble {kind!r}")


class TanhGaussianActor(nn.Module):
    """SAC's policy: a Gaussian squashed by tanh and rescaled to the action box."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], low, high):
        super().__init__()
        self.trunk = mlp(obs_dim, hidden[:-1], hidden[-1])
        self.head = nn.Linear(hidden[-1], 2 * act_dim)
        low_t, high_t = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("scale", (high_t - low_t) / 2)
        self.register_buffer("bias", (high_t + low_t) / 2)

    def _dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = F.relu(self.trunk(obs))
        mean, log_std = self.head(h).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised sample and the log-density of its squashed value in [-1, 1]^d.

        The entropy term of SAC uses this density, as the public code and every common SAC do:
        the action box's scale does not enter it. With it, an env with narrow bounds (Humanoid,
        +-0.4) would get a constant living penalty in every soft target (algorithms.md s. 2).
        Exact densities on the box are `SquashedGaussianPolicy.log_prob`'s job (CSIL, BC).
        """
        mean, log_std = self._dist(obs)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        # log N(u; mean, std), summed over action dims
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log |d tanh(u)/du| = log(1 - tanh^2 u), computed stably
        logp = logp - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u) * self.scale + self.bias, logp

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """The squashed mean, or a sample (the same draws as `sample`), on obs [B, d]; the lean
        path, called once per env step."""
        raw, _ = self.forward_cached(obs)
        mean, log_std = raw.chunk(2, dim=-1)
        if not deterministic:
            mean = mean + log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp() * torch.randn_like(mean)
        return torch.tanh(mean) * self.scale + self.bias

    # Hand-written passes for SAC's hot loop, on 2-D obs [B, d] (see EnsembleMLP).
    def linears(self) -> list[nn.Linear]:
        return [m for m in self.trunk if isinstance(m, nn.Linear)] + [self.head]

    def forward_cached(self, obs: torch.Tensor, low: list[torch.Tensor] | None = None
                       ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The head's raw output [B, 2 act] (mean, unclamped log-std) and each layer's input;
        `low`: bf16 copies of the parameters (hidden layers in bf16, the head in fp32)."""
        layers, inputs, x = self.linears(), [], obs
        for i, lin in enumerate(layers):
            if i == len(layers) - 1:
                x = _f32(x)
                inputs.append(x)
                x = torch.addmm(lin.bias, x, lin.weight.t())
                continue
            inputs.append(x)
            if low is not None:
                x = torch.addmm(low[2 * i + 1], _bf16(x), low[2 * i].t()).relu_()
            else:
                x = torch.addmm(lin.bias, x, lin.weight.t()).relu_()
        return x, inputs

    def backward_cached(self, inputs: list[torch.Tensor], d: torch.Tensor,
                        grads: list[torch.Tensor], low: list[torch.Tensor] | None = None) -> None:
        """Backpropagate d = dL/d(raw head output) into `grads` (views laid out like
        `parameters()`: trunk layers' weight and bias, then the head's)."""
        layers = self.linears()
        for i in reversed(range(len(layers))):
            h = inputs[i]
            if i == len(layers) - 1 or low is None:
                h, w = _f32(h), layers[i].weight
            else:
                h, d, w = _bf16(h), _bf16(d), low[2 * i]
            if d.dtype == torch.float32:
                torch.mm(d.t(), h, out=grads[2 * i])
                torch.sum(d, 0, out=grads[2 * i + 1])
            else:  # bf16 product, fp32 gradient
                grads[2 * i].copy_(torch.mm(d.t(), h))
                grads[2 * i + 1].copy_(d.sum(0, dtype=torch.float32))
            if i > 0:
                d = torch.mm(d, w.detach())
                d = relu_backward(d, inputs[i] if d.dtype == inputs[i].dtype else h)


def reward_mlp(in_dim: int, hidden: Sequence[int]) -> nn.Sequential:
    """The public code's MLPReward layout: Linear(in, h1) with no activation after it, then one
    Linear(h_i, h_i+1) + ReLU per further hidden size, then Linear(h_last, 1). For 64-64 that is
    one nonlinearity, not two (algorithms.md section 3)."""
    layers: list[nn.Module] = [nn.Linear(in_dim, hidden[0])]
    for h_in, h_out in zip(hidden[:-1], hidden[1:], strict=True):
        layers += [nn.Linear(h_in, h_out), nn.ReLU()]
    layers.append(nn.Linear(hidden[-1], 1))
    return nn.Sequential(*layers)


class RewardNet(nn.Module):
    """r_theta (ML-IRL, RKL, OPT-AIL): `reward_mlp`, output clamped to +-clip (10 in the paper)."""

    def __init__(self, in_dim: int, hidden: Sequence[int], clip: float = 10.0):
        super().__init__()
        self.net = reward_mlp(in_dim, hidden)
        self.clip = clip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1).clamp(-self.clip, self.clip)


class ClampedMLP(nn.Module):
    """A scalar logit (a discriminator): MLP with a chosen activation, output clamped to +-clip."""

    def __init__(self, in_dim: int, hidden: Sequence[int], clip: float = 10.0,
                 act: type[nn.Module] = nn.Tanh):
        super().__init__()
        self.net = mlp(in_dim, hidden, 1, act)
        self.clip = clip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1).clamp(-self.clip, self.clip)


class ResidualTanhDiscriminator(nn.Module):
    """f-IRL's (RKL's) state discriminator: Linear(d, h), then `blocks` residual blocks
    x <- x + tanh(W x + b), then Linear(h, 1); the logit is clamped to +-clip."""

    def __init__(self, in_dim: int, hidden: int = 128, blocks: int = 2, clip: float = 10.0):
        super().__init__()
        self.first = nn.Linear(in_dim, hidden)
        self.blocks = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(blocks))
        self.last = nn.Linear(hidden, 1)
        self.clip = clip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.first(x)
        for block in self.blocks:
            h = h + torch.tanh(block(h))
        return self.last(h).squeeze(-1).clamp(-self.clip, self.clip)


class SquashedGaussianPolicy(TanhGaussianActor):
    """A tanh-squashed Gaussian on the action box with an exact log-density of given actions
    (BC and CSIL's q(a|s)); sampling and the deterministic (mean) action are the actor's.

    The density lives on the open box, like the uniform prior p(a) it is compared with. Actions
    on (or numerically at) the boundary are pulled `eps` inside, in units of the half-width,
    before atanh, so log q stays finite.
    """

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
        mean, log_std = self._dist(obs)
        y = ((act - self.bias) / self.scale).clamp(-1.0 + eps, 1.0 - eps)
        u = torch.atanh(y)
        logp = (-0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi))
        logp = logp - torch.log1p(-y * y)  # log |d tanh(u)/du| = log(1 - y^2)
        return logp.sum(-1) - torch.log(self.scale).sum()


class GaussianPolicy(nn.Module):
    """A plain, unsquashed Gaussian q(a|s) on the raw action (MLP with ReLU after every hidden
    layer, a head for mean and log-std, log-std clamped to [-20, 2]): the public code's CSIL
    prior. Its density lives on R^d, not on the box, so log q of an action far from the mean
    is a quadratic penalty of moderate size rather than an atanh blow-up near the boundary."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim)

    def _dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor, eps: float = 0.0) -> torch.Tensor:
        """log N(act; mean(s), std(s)) summed over action dims (`eps` unused: no boundary)."""
        mean, log_std = self._dist(obs)
        z = (act - mean) / log_std.exp()
        return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
