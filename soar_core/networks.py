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

    def act(self, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
        if deterministic:
            mean, _ = self._dist(obs)
            return torch.tanh(mean) * self.scale + self.bias
        return self.sample(obs)[0]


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
