"""The learners' equations against hand-computed values (rlax style)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from shiftrl.learners.losses import (
    advantage_weights,
    atanh_clipped,
    categorical_entropy,
    clip_to_return_bounds,
    ensemble_mse,
    expected_value,
    expectile_loss,
    sac_discrete_actor_loss,
    soft_expected_value,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
    td_target,
    temperature_loss,
    weighted_nll,
)

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    # Tiny networks: a second OpenMP thread only adds synchronisation, and on a shared 2-core machine a busy
    # neighbour makes every parallel region wait (measured: 800 → 12 updates/s). Restored afterwards.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def t(x: object) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float32)


def close(a: torch.Tensor, expected: object, atol: float = 1e-6) -> None:
    np.testing.assert_allclose(a.detach().numpy(), np.asarray(expected, dtype=np.float64), rtol=1e-6, atol=atol)


def test_td_target_termination_stops_bootstrapping() -> None:
    # y = r + γ(1 − term)V': [1 + 0.9·2, 0.5 + 0] — the second transition is terminal.
    close(td_target(t([1.0, 0.5]), t([0.0, 1.0]), t([2.0, 3.0]), 0.9), [2.8, 0.5])


def test_clip_to_return_bounds_by_hand() -> None:
    # Rewards in [−0.1, 1], γ = 0.9: every return lies in [−0.1/0.1, 1/0.1] = [−1, 10].
    close(clip_to_return_bounds(t([-5.0, -1.0, 3.0, 10.0, 12.0]), t(-0.1), t(1.0), 0.9), [-1.0, -1.0, 3.0, 10.0, 10.0])
    # Rewards in [0.2, 0.5], γ = 0.5: a terminated episode can return 0, so the bounds are [0, 1], not [0.4, 1].
    close(clip_to_return_bounds(t([-3.0, 0.3, 7.0]), t(0.2), t(0.5), 0.5), [0.0, 0.3, 1.0])
    # All rewards negative: [−2/0.5, 0] = [−4, 0].
    close(clip_to_return_bounds(t([-9.0, -1.0, 2.0]), t(-2.0), t(-1.0), 0.5), [-4.0, -1.0, 0.0])


def test_expected_value_discrete_and_ensemble() -> None:
    close(expected_value(t([[0.25, 0.75]]), t([[4.0, 8.0]])), [7.0])
    # Ensemble leading dim: (E=2, B=1, A=2) with shared probabilities (B=1, A=2).
    close(expected_value(t([[0.25, 0.75]]), t([[[4.0, 8.0]], [[0.0, 4.0]]])), [[7.0], [3.0]])


def test_soft_expected_value() -> None:
    # 0.5(1 − 0.1 ln ½) + 0.5(3 − 0.1 ln ½) = 2 + 0.1 ln 2
    lp = math.log(0.5)
    close(soft_expected_value(t([[0.5, 0.5]]), t([[lp, lp]]), t([[1.0, 3.0]]), t(0.1)), [2.0 + 0.1 * math.log(2)])


def test_categorical_entropy_uniform() -> None:
    lp = math.log(0.25)
    close(categorical_entropy(t([[0.25] * 4]), t([[lp] * 4])), [math.log(4)])


def test_advantage_weights_batch_softmax() -> None:
    # A/λ = [0, ln 3] → softmax [¼, ¾] → ×B=2 → [0.5, 1.5]; the cap 1.2 then clips the second.
    adv = t([0.0, 0.5 * math.log(3)])
    close(advantage_weights(adv, 0.5, "batch"), [0.5, 1.5])
    close(advantage_weights(adv, 0.5, "batch", max_weight=1.2), [0.5, 1.2])
    # Shift invariance: adding a constant to every advantage changes nothing.
    close(advantage_weights(adv + 100.0, 0.5, "batch"), [0.5, 1.5], atol=1e-5)


def test_advantage_weights_raw_exp_and_cap() -> None:
    adv = t([0.0, 0.5 * math.log(3)])
    close(advantage_weights(adv, 0.5, "none"), [1.0, 3.0])
    close(advantage_weights(adv, 0.5, "none", max_weight=2.0), [1.0, 2.0])


def test_advantage_weights_never_overflow() -> None:
    huge = t([1000.0, 0.0])
    close(advantage_weights(huge, 0.01, "none", max_weight=100.0), [100.0, 1.0])
    close(advantage_weights(huge, 0.01, "batch"), [2.0, 0.0])


def test_advantage_weights_rejects_unknown_normalisation() -> None:
    with pytest.raises(ValueError, match="normalisation"):
        advantage_weights(t([0.0]), 1.0, "whiten")  # type: ignore[arg-type]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=1, max_size=64), st.floats(0.01, 10.0))
def test_batch_weights_have_mean_one(values: list[float], lam: float) -> None:
    w = advantage_weights(t(values), lam, "batch")
    assert torch.isfinite(w).all()
    assert abs(float(w.mean()) - 1.0) < 1e-4


def test_weighted_nll() -> None:
    # −mean(1·(−1), 0.5·(−2)) = 1
    close(weighted_nll(t([-1.0, -2.0]), t([1.0, 0.5])), 1.0)


def test_expectile_loss() -> None:
    # u = [2, −1], τ = 0.7: (0.7·4 + 0.3·1)/2 = 1.55; τ = 0.5 is half the mean squared error.
    close(expectile_loss(t([2.0, -1.0]), 0.7), 1.55)
    close(expectile_loss(t([2.0, -1.0]), 0.5), 0.5 * 2.5)


def test_ensemble_mse_per_member() -> None:
    close(ensemble_mse(t([[1.0, 2.0], [3.0, 4.0]]), t([1.0, 0.0])), [2.0, 10.0])


def test_atanh_clipped_is_finite_on_the_bounds() -> None:
    out = atanh_clipped(t([-1.0, 0.0, 1.0]))
    assert torch.isfinite(out).all()
    close(out, [-np.arctanh(np.float32(1 - 1e-5)), 0.0, np.arctanh(np.float32(1 - 1e-5))], atol=1e-4)


def test_tanh_gaussian_log_prob_hand_values() -> None:
    # u = 0: log N(0; 0, 1) − log(1 − tanh²0) = −½ln2π.
    # u = 1: −½ − ½ln2π − log(1 − tanh²1) = −1.4189385 + 0.8675617.
    lp = tanh_gaussian_log_prob(t([[0.0], [0.0]]), t([[0.0], [0.0]]), t([[0.0], [1.0]]))
    close(lp, [-LOG_SQRT_2PI, -0.5513768722386184], atol=1e-5)
    # Dimensions add up: two independent dims at u = 0.
    close(tanh_gaussian_log_prob(t([[0.0, 0.0]]), t([[0.0, 0.0]]), t([[0.0, 0.0]])), [-2 * LOG_SQRT_2PI])


def test_tanh_gaussian_log_prob_stable_for_large_pre_tanh() -> None:
    # Naively log(1 − tanh²(20)) = log(0) = −inf; the softplus form gives 2(ln2 − 20 − softplus(−40)).
    lp = tanh_gaussian_log_prob(t([[20.0]]), t([[0.0]]), t([[20.0]]))
    close(lp, [-LOG_SQRT_2PI - 2 * (math.log(2) - 20.0)], atol=1e-4)


def test_tanh_gaussian_sample_is_reparameterised() -> None:
    # μ = 0, σ = 2, ε = 0.5 → u = 1, a = tanh 1; log π = −⅛ − ln2 − ½ln2π − log(1 − tanh²1).
    mean = t([[0.0]]).requires_grad_(True)
    action, lp = tanh_gaussian_sample(mean, t([[math.log(2.0)]]), t([[0.5]]))
    close(action, [[math.tanh(1.0)]])
    close(lp, [-0.8695240527985638], atol=1e-5)
    action.sum().backward()  # type: ignore[no-untyped-call]
    assert mean.grad is not None
    close(mean.grad, [[1 - math.tanh(1.0) ** 2]])


def test_sac_discrete_actor_loss() -> None:
    # Σ_a ½(0.1 ln ½ − Q) = 0.1 ln ½ − 2
    lp = math.log(0.5)
    loss = sac_discrete_actor_loss(t([[0.5, 0.5]]), t([[lp, lp]]), t([[1.0, 3.0]]), t(0.1))
    close(loss, 0.1 * lp - 2.0)


def test_temperature_loss_and_gradient_sign() -> None:
    log_alpha = t(math.log(0.5)).requires_grad_(True)
    loss = temperature_loss(log_alpha, t([1.0, 2.0]), target_entropy=1.0)  # mean(H − H̄) = 0.5
    close(loss, math.log(0.5) * 0.5)
    loss.backward()  # type: ignore[no-untyped-call]
    assert log_alpha.grad is not None
    close(log_alpha.grad, 0.5)  # entropy above target → positive gradient → α decreases
