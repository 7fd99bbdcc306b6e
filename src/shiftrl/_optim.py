"""A lean ``step`` for ``torch.optim.Adam``/``AdamW``: the same arithmetic without the per-call bookkeeping.

``Adam.step`` collects every group's parameters, gradients and moment buffers again on each call and runs its
profiler and hook wrappers. At this project's network sizes (2×64 on the gridworld) that bookkeeping costs more
than the update arithmetic itself. :class:`LeanAdam` collects the lists once, after the optimiser's own first
step has created its state, and then calls the functional ``torch.optim.adam.adam`` that ``Adam.step`` calls,
with the same arguments (for fused groups, the two kernels that function ends in) — so weights and moments are
bit-identical to ``Adam.step`` (tests/test_optim.py), and records made before it rerun byte-identically.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.optim.adam import adam

__all__ = ["LeanAdam"]

# (param group, its parameters, exp_avg, exp_avg_sq and step buffers), each list in the group's parameter order.
_Group = tuple[dict[str, Any], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor]]


class LeanAdam:
    """Wraps an ``Adam`` or ``AdamW`` optimiser; :meth:`step` and :meth:`zero_grad` replace the optimiser's own.

    The optimiser stays the owner of its state (``state_dict``/``load_state_dict`` go to it); call
    :meth:`invalidate` after loading a state so the cached buffer lists are collected again. A step where some
    parameter has no gradient, or an option the lean path does not cover (amsgrad, capturable, differentiable,
    tensor learning rates, gradient scaling), goes through ``optimizer.step()`` unchanged.
    """

    def __init__(self, optimizer: torch.optim.Adam) -> None:
        if not isinstance(optimizer, torch.optim.Adam | torch.optim.AdamW):
            raise TypeError(f"LeanAdam: expected torch.optim.Adam or AdamW, got {type(optimizer).__name__}")
        self.optimizer = optimizer
        self._params: list[torch.Tensor] = [p for g in optimizer.param_groups for p in g["params"]]
        self._groups: list[_Group] | None = None

    def invalidate(self) -> None:
        """Forget the cached buffer lists (after ``optimizer.load_state_dict``)."""
        self._groups = None

    def zero_grad(self) -> None:
        """``optimizer.zero_grad(set_to_none=True)``."""
        for p in self._params:
            p.grad = None

    def _collect(self) -> None:
        groups: list[_Group] = []
        for group in self.optimizer.param_groups:
            if group["amsgrad"] or group["capturable"] or group["differentiable"] or torch.is_tensor(group["lr"]):
                self._groups = None
                return
            params = list(group["params"])
            if len({(p.device, p.dtype) for p in params}) > 1:  # the direct fused call takes one device and dtype
                self._groups = None
                return
            states = [self.optimizer.state[p] for p in params]
            if any(len(s) == 0 or torch.is_complex(p) for s, p in zip(states, params, strict=True)):
                self._groups = None
                return
            groups.append(
                (
                    group,
                    params,
                    [s["exp_avg"] for s in states],
                    [s["exp_avg_sq"] for s in states],
                    [s["step"] for s in states],
                )
            )
        self._groups = groups

    def step(self) -> None:
        """One optimiser step, bit-identical to ``optimizer.step()``."""
        if self._groups is None or getattr(self.optimizer, "grad_scale", None) is not None:
            self.optimizer.step()
            self._collect()
            return
        grads = [p.grad for p in self._params]
        if any(g is None for g in grads):
            self.optimizer.step()  # Adam skips parameters without a gradient; so does it here
            return
        with torch.no_grad():
            begin = 0
            for group, params, exp_avgs, exp_avg_sqs, steps in self._groups:
                group_grads = grads[begin : begin + len(params)]
                begin += len(params)
                beta1, beta2 = group["betas"]
                hyper: dict[str, Any] = {
                    "amsgrad": False,
                    "lr": group["lr"],
                    "beta1": beta1,
                    "beta2": beta2,
                    "weight_decay": group["weight_decay"],
                    "eps": group["eps"],
                    "maximize": group["maximize"],
                    "grad_scale": None,
                    "found_inf": None,
                }
                if group["fused"] and not torch.is_tensor(beta1) and not torch.is_tensor(beta2):
                    # What torch.optim.adam._fused_adam does for one device and dtype, minus its regrouping.
                    torch._foreach_add_(steps, 1)
                    kernel = torch._fused_adamw_ if group["decoupled_weight_decay"] else torch._fused_adam_
                    kernel(params, group_grads, exp_avgs, exp_avg_sqs, [], steps, **hyper)  # type: ignore[arg-type]
                    continue
                adam(
                    params,
                    group_grads,  # type: ignore[arg-type]
                    exp_avgs,
                    exp_avg_sqs,
                    [],
                    steps,
                    has_complex=False,
                    foreach=group["foreach"],
                    capturable=False,
                    differentiable=False,
                    fused=group["fused"],
                    decoupled_weight_decay=group["decoupled_weight_decay"],
                    **hyper,
                )
