"""LeanAdam: the same weights and moments as torch's own Adam/AdamW step, bit for bit."""

from __future__ import annotations

import copy
from collections.abc import Callable

import pytest
import torch
from torch import nn

from shiftrl._optim import LeanAdam


def _net(seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(6, 8), nn.ReLU(), nn.Linear(8, 3))


def _train(net: nn.Module, opt: torch.optim.Optimizer, lean: LeanAdam | None, steps: int, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        x = torch.randn(16, 6, generator=g)
        loss = net(x).pow(2).mean()
        if lean is None:
            opt.zero_grad(set_to_none=True)
        else:
            lean.zero_grad()
        loss.backward()
        if lean is None:
            opt.step()
        else:
            lean.step()


def _state(net: nn.Module, opt: torch.optim.Optimizer) -> list[torch.Tensor]:
    out = [p.detach().clone() for p in net.parameters()]
    for p in net.parameters():
        st = opt.state[p]
        out += [st["exp_avg"].clone(), st["exp_avg_sq"].clone(), st["step"].clone()]
    return out


def _fused(params: list[torch.Tensor]) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=1e-2, fused=True)


def _pair(
    make: Callable[[list[torch.Tensor]], torch.optim.Optimizer],
) -> tuple[nn.Sequential, torch.optim.Optimizer, nn.Sequential, torch.optim.Optimizer, LeanAdam]:
    """Two identical networks, each with its optimiser from ``make``; the second stepped through LeanAdam."""
    ref_net, lean_net = _net(0), _net(0)
    ref_opt, lean_opt = make(list(ref_net.parameters())), make(list(lean_net.parameters()))
    return ref_net, ref_opt, lean_net, lean_opt, LeanAdam(lean_opt)  # type: ignore[arg-type]


def _assert_same(
    ref_net: nn.Module, ref_opt: torch.optim.Optimizer, net: nn.Module, opt: torch.optim.Optimizer
) -> None:
    for a, b in zip(_state(ref_net, ref_opt), _state(net, opt), strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize(
    "make",
    [
        lambda ps: torch.optim.Adam(ps, lr=1e-2, fused=True),
        lambda ps: torch.optim.Adam(ps, lr=1e-2),
        lambda ps: torch.optim.AdamW(ps, lr=1e-2, weight_decay=0.1),
        lambda ps: torch.optim.AdamW(ps, lr=1e-2, weight_decay=0.1, fused=True),
        lambda ps: torch.optim.Adam([{"params": ps[:2], "lr": 1e-2}, {"params": ps[2:], "lr": 3e-3}], fused=True),
    ],
    ids=["adam-fused", "adam", "adamw", "adamw-fused", "two-groups"],
)
def test_lean_step_is_bit_identical_to_adam_step(make: Callable[[list[torch.Tensor]], torch.optim.Optimizer]) -> None:
    ref_net, ref_opt, lean_net, lean_opt, lean = _pair(make)
    _train(ref_net, ref_opt, None, 25, seed=1)
    _train(lean_net, lean_opt, lean, 25, seed=1)
    _assert_same(ref_net, ref_opt, lean_net, lean_opt)


def test_lean_step_after_load_state_dict_uses_the_loaded_buffers() -> None:
    ref_net, ref_opt, lean_net, lean_opt, lean = _pair(_fused)
    _train(ref_net, ref_opt, None, 5, seed=1)
    _train(lean_net, lean_opt, lean, 3, seed=7)  # diverge, then restore the reference's state
    lean_net.load_state_dict(ref_net.state_dict())
    lean_opt.load_state_dict(copy.deepcopy(ref_opt.state_dict()))
    lean.invalidate()
    _train(ref_net, ref_opt, None, 5, seed=2)
    _train(lean_net, lean_opt, lean, 5, seed=2)
    _assert_same(ref_net, ref_opt, lean_net, lean_opt)


def test_parameters_without_gradient_are_skipped_like_adam() -> None:
    ref_net, ref_opt, lean_net, lean_opt, lean = _pair(_fused)
    _train(ref_net, ref_opt, None, 2, seed=1)
    _train(lean_net, lean_opt, lean, 2, seed=1)
    for net, opt, lean_or_none in ((ref_net, ref_opt, None), (lean_net, lean_opt, lean)):
        x = torch.ones(4, 6)
        loss = net[0](x).sum()  # only the first layer gets gradients
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if lean_or_none is None:
            opt.step()
        else:
            lean_or_none.step()
    _assert_same(ref_net, ref_opt, lean_net, lean_opt)


def test_rejects_other_optimisers() -> None:
    with pytest.raises(TypeError, match=r"expected torch\.optim\.Adam or AdamW, got SGD"):
        LeanAdam(torch.optim.SGD(_net(0).parameters(), lr=0.1))  # type: ignore[arg-type]


def test_foreach_adamw_is_bit_identical_to_the_per_tensor_loop() -> None:
    # The domain classifiers use AdamW(foreach=True) for speed; records made with the per-tensor default must
    # still rerun byte-identically, which needs the two implementations to agree bit for bit.
    ref_net, fast_net = _net(0), _net(0)
    ref_opt = torch.optim.AdamW(ref_net.parameters(), lr=1e-2, weight_decay=0.1, foreach=False)
    fast_opt = torch.optim.AdamW(fast_net.parameters(), lr=1e-2, weight_decay=0.1, foreach=True)
    _train(ref_net, ref_opt, None, 25, seed=3)
    _train(fast_net, fast_opt, LeanAdam(fast_opt), 25, seed=3)
    for a, b in zip(_state(ref_net, ref_opt), _state(fast_net, fast_opt), strict=True):
        assert torch.equal(a, b)
