"""Networks: MLPs, a fused critic ensemble, a categorical and a tanh-Gaussian policy.

Observations of any shape are flattened inside the networks (``(B, *obs_shape) -> (B, obs_dim)``), so a highway
kinematics matrix ``(5, 5)`` and a one-hot grid vector go through the same code.

The critic ensemble (twin Q) keeps its members' weights stacked, ``(E, in, out)``, and evaluates all members with
one ``torch.baddbmm`` per layer: one kernel and one autograd node per layer instead of ``E``, which is what makes
an update cheap at these sizes (≈1.4× faster than two ``nn.Sequential`` on 2 CPU threads, batch 256, 2×256).

Tabular inputs: when every observation is one-hot (a tabular state such as a gridworld cell), a network can be
given a :class:`TabularIndex` instead of relying on the dense input. It then evaluates each *distinct* state of the
batch once — the first layer as a row lookup (a one-hot row times W is W's row) and the rest on the ``U`` distinct
rows — and spreads the outputs back to the batch. The function and its gradients are the same; only the order of
float additions differs (gradients of a repeated state are summed before the matrix products instead of inside
them), so results agree with the dense path up to rounding, not bit for bit.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

__all__ = [
    "MLP",
    "CategoricalPolicy",
    "EnsembleLayerNorm",
    "EnsembleLinear",
    "EnsembleMLP",
    "TabularIndex",
    "TanhGaussianPolicy",
    "gaussian_noise",
    "one_hot_index",
    "softmax_policy",
    "tabular_index",
]


class TabularIndex(NamedTuple):
    """The distinct one-hot states of a batch: ``rows`` int64 ``(U,)`` (sorted state ids) and ``inverse`` int64
    ``(B,)`` with ``rows[inverse] == state id of each batch row``."""

    rows: torch.Tensor
    inverse: torch.Tensor


def tabular_index(state_ids: torch.Tensor) -> TabularIndex:
    """:class:`TabularIndex` of a batch's state ids (int64 ``(B,)``, the position of each row's 1)."""
    rows, inverse = torch.unique(state_ids, sorted=True, return_inverse=True)
    return TabularIndex(rows, inverse)


def one_hot_index(observations: np.ndarray) -> np.ndarray | None:
    """Position of the 1 in each flattened row, int64 ``(N,)``, if *every* row is one-hot; else ``None``.

    One-hot means exactly one entry equal to 1 and all others 0 (so ``row @ W == W[position]`` exactly).
    """
    arr = np.asarray(observations)
    if arr.ndim < 2 or arr.size == 0 or arr.dtype.kind not in "fiub":
        return None
    flat = arr.reshape(len(arr), -1)
    position = flat.argmax(axis=1)
    hot = flat[np.arange(len(flat)), position]
    if not (np.all(hot == 1) and np.all(np.count_nonzero(flat, axis=1) == 1)):
        return None
    out: np.ndarray = position.astype(np.int64)
    return out


def _mlp_layers(
    in_dim: int, hidden_sizes: Sequence[int], out_dim: int, layer_norm_eps: float | None = None
) -> nn.Sequential:
    """Linear → [LayerNorm] → ReLU per hidden layer, then a linear output (LayerNorm when an eps is given)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden_sizes:
        layers.append(nn.Linear(d, h))
        if layer_norm_eps is not None:  # ones/zeros init: draws nothing, so the Linear weights stay the same
            layers.append(nn.LayerNorm(h, eps=layer_norm_eps))
        layers.append(nn.ReLU(inplace=True))  # in place: linear and layer-norm backward never need its output
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class MLP(nn.Module):
    """ReLU MLP on flattened inputs: ``(B, *in_shape) -> (B, out_dim)``.

    ``layer_norm_eps`` (None: none) puts a LayerNorm with that epsilon after every hidden linear layer.
    """

    def __init__(
        self, in_dim: int, hidden_sizes: Sequence[int], out_dim: int, layer_norm_eps: float | None = None
    ) -> None:
        super().__init__()
        self.net = _mlp_layers(in_dim, hidden_sizes, out_dim, layer_norm_eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.net(x.flatten(1))
        return out


class EnsembleLinear(nn.Module):
    """``E`` independent linear layers evaluated together: ``(E, B, in) -> (E, B, out)``.

    Each member is initialised like ``nn.Linear`` (weights and biases uniform in ±1/√in).
    """

    def __init__(self, n_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(n_members, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_members, 1, out_features).uniform_(-bound, bound))

    def params(self, detach: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(weight ``(E, in, out)``, bias ``(E, 1, out)``), cut from autograd when ``detach``."""
        return (self.weight.detach(), self.bias.detach()) if detach else (self.weight, self.bias)

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        weight, bias = self.params(detach_params)
        return torch.baddbmm(bias, x, weight)


class EnsembleLayerNorm(nn.Module):
    """``E`` independent LayerNorms: each row of each member normalised over its features, then that member's
    affine map: ``(E, B, F) -> (E, B, F)``, weight ``(E, 1, F)`` (init 1) and bias ``(E, 1, F)`` (init 0).

    One ``layer_norm`` without affine over the stacked members and one ``addcmul`` — no loop over members
    (``nn.LayerNorm``'s own affine has one weight for all members).
    """

    def __init__(self, n_members: int, features: int, eps: float) -> None:
        super().__init__()
        self.features = features
        self.eps = float(eps)
        self.weight = nn.Parameter(torch.ones(n_members, 1, features))
        self.bias = nn.Parameter(torch.zeros(n_members, 1, features))

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        weight, bias = (self.weight.detach(), self.bias.detach()) if detach_params else (self.weight, self.bias)
        return torch.addcmul(bias, F.layer_norm(x, (self.features,), eps=self.eps), weight)


class EnsembleMLP(nn.Module):
    """``E`` ReLU MLPs sharing one input: ``(B, *in_shape) -> (E, B, out_dim)``.

    ``detach_params=True`` evaluates the members with their weights cut from autograd: gradients then reach the
    *input* only (the SAC actor differentiates Q through its action without touching the critic's weights).
    ``layer_norm_eps`` (None: none) puts a per-member :class:`EnsembleLayerNorm` after every hidden layer
    (Linear → LayerNorm → ReLU, as RLPD's and ReBRAC's critics); its parameters live in ``norms``, so the
    state-dict keys of a network without it are unchanged.
    """

    def __init__(
        self,
        n_members: int,
        in_dim: int,
        hidden_sizes: Sequence[int],
        out_dim: int,
        layer_norm_eps: float | None = None,
    ) -> None:
        super().__init__()
        self.n_members = n_members
        dims = [in_dim, *hidden_sizes, out_dim]
        self.layers = nn.ModuleList(EnsembleLinear(n_members, a, b) for a, b in itertools.pairwise(dims))
        self.norms = nn.ModuleList(
            [] if layer_norm_eps is None else [EnsembleLayerNorm(n_members, h, layer_norm_eps) for h in hidden_sizes]
        )

    def forward(
        self, x: torch.Tensor, detach_params: bool = False, tabular: TabularIndex | None = None
    ) -> torch.Tensor:
        """``(B, *in_shape) -> (E, B, out_dim)``; with ``tabular`` the rows of ``x`` must be those one-hot states."""
        if tabular is not None:
            return self._forward_tabular(tabular, detach_params)
        flat = x.flatten(1)
        h = flat.unsqueeze(0).expand(self.n_members, *flat.shape)  # (E, B, in), no copy
        last = len(self.layers) - 1
        norms = list(self.norms)
        for i, layer in enumerate(self.layers):
            h = layer(h, detach_params)
            if i < last:
                if norms:
                    h = norms[i](h, detach_params)
                h = torch.relu_(h)  # in place is safe: baddbmm's (and addcmul's) backward needs inputs, not output
        return h

    def _forward_tabular(self, tabular: TabularIndex, detach_params: bool) -> torch.Tensor:
        # The dense loop's ops on the U distinct states, called directly (module calls cost more than these
        # (U, 64) products on a CPU); the first layer is a lookup: a one-hot row times W is W's row.
        # LayerNorm acts on each row alone, so it commutes with evaluating distinct states only.
        h = torch.empty(0)
        norms = list(self.norms)
        for i, layer in enumerate(self.layers):
            assert isinstance(layer, EnsembleLinear)
            weight, bias = layer.params(detach_params)
            if i > 0 and norms:
                h = norms[i - 1](h, detach_params)
            h = weight.index_select(1, tabular.rows) + bias if i == 0 else torch.baddbmm(bias, torch.relu_(h), weight)
        return h.index_select(1, tabular.inverse)  # (E, U, out) -> (E, B, out)


class CategoricalPolicy(nn.Module):
    """π(a|s) over ``n_actions`` discrete actions: observations → logits ``(B, n_actions)``."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = _mlp_layers(obs_dim, hidden_sizes, n_actions)

    def forward(self, obs: torch.Tensor, tabular: TabularIndex | None = None) -> torch.Tensor:
        """Logits ``(B, n_actions)``; with ``tabular`` the rows of ``obs`` must be those one-hot states."""
        if tabular is None:
            logits: torch.Tensor = self.net(obs.flatten(1))
            return logits
        first = self.net[0]
        assert isinstance(first, nn.Linear)
        h = first.weight.t().index_select(0, tabular.rows) + first.bias  # (U, hidden): one-hot rows @ Wᵀ, a lookup
        for layer in list(self.net)[1:]:
            # nn.Linear and nn.ReLU(inplace=True) as their forward calls them, without the module call.
            h = F.linear(h, layer.weight, layer.bias) if isinstance(layer, nn.Linear) else torch.relu_(h)
        return h.index_select(0, tabular.inverse)  # (U, n_actions) -> (B, n_actions)

    def act(self, obs: torch.Tensor, deterministic: bool, rng: np.random.Generator | None) -> torch.Tensor:
        """Mode (argmax) or a sample by the Gumbel-max trick with noise from ``rng``: int64 ``(B,)``."""
        logits = self.forward(obs)
        if deterministic or rng is None:
            return logits.argmax(dim=-1)
        gumbel = torch.from_numpy(rng.gumbel(size=tuple(logits.shape)).astype(np.float32))
        return (logits + gumbel).argmax(dim=-1)


class TanhGaussianPolicy(nn.Module):
    """A tanh-squashed diagonal Gaussian on [-1, 1]^act_dim: observations → (mean, log_std), each ``(B, act_dim)``.

    ``log_std`` is squashed smoothly into ``[log_std_min, log_std_max]`` (a tanh rescale, not a hard clamp, so its
    gradient never vanishes at the bounds).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int],
        log_std_min: float = -5.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.act_dim = act_dim
        self.log_std_min = float(log_std_min)
        self.log_std_max = float(log_std_max)
        self.net = _mlp_layers(obs_dim, hidden_sizes, 2 * act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out: torch.Tensor = self.net(obs.flatten(1))
        mean, raw = torch.chunk(out, 2, dim=-1)
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        log_std = self.log_std_min + half_range * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def act(self, obs: torch.Tensor, deterministic: bool, rng: np.random.Generator | None) -> torch.Tensor:
        """tanh(mean), or tanh(mean + std·ε) with ε ~ N(0, I) drawn from ``rng``: float32 ``(B, act_dim)``."""
        mean, log_std = self.forward(obs)
        if deterministic or rng is None:
            return torch.tanh(mean)
        eps = torch.from_numpy(rng.standard_normal(size=tuple(mean.shape)).astype(np.float32))
        return torch.tanh(mean + log_std.exp() * eps)


def gaussian_noise(shape: Sequence[int], generator: torch.Generator) -> torch.Tensor:
    """ε ~ N(0, I) of ``shape`` from an explicit generator (the learner's update-noise stream)."""
    return torch.randn(tuple(shape), generator=generator)


def softmax_policy(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(probabilities, log-probabilities) of categorical ``logits`` ``(B, A)``, computed stably."""
    log_probs = F.log_softmax(logits, dim=-1)
    return log_probs.exp(), log_probs
