"""The tabular path of the networks and of AWAC (``AWACConfig.tabular_inputs``): the same function and gradients."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, AWACLearner, TensorData
from shiftrl.learners.networks import CategoricalPolicy, EnsembleMLP, TabularIndex, one_hot_index, tabular_index


def test_one_hot_index_of_one_hot_rows_and_none_otherwise() -> None:
    eye = np.eye(4, dtype=np.float32)
    assert one_hot_index(eye[[2, 0, 3, 3]]).tolist() == [2, 0, 3, 3]  # type: ignore[union-attr]
    assert one_hot_index(eye[[1]].reshape(1, 2, 2)).tolist() == [1]  # type: ignore[union-attr]  # any shape
    assert one_hot_index(np.array([[0.0, 2.0, 0.0]])) is None  # the hot entry must be exactly 1
    assert one_hot_index(np.array([[1.0, 1.0, 0.0]])) is None  # exactly one nonzero entry
    assert one_hot_index(np.array([[0.0, 0.0, 0.0]])) is None
    assert one_hot_index(np.array([[1.0, -0.5]])) is None
    assert one_hot_index(np.zeros((0, 3))) is None


def test_tabular_index_rows_and_inverse() -> None:
    tab = tabular_index(torch.tensor([5, 1, 5, 3, 1]))
    assert tab.rows.tolist() == [1, 3, 5]
    assert tab.inverse.tolist() == [2, 0, 2, 1, 0]


@settings(max_examples=25, deadline=None)
@given(
    ids=st.lists(st.integers(0, 11), min_size=1, max_size=40),
    seed=st.integers(0, 2**16),
    members=st.integers(1, 3),
)
def test_tabular_forward_and_gradients_equal_the_dense_path(ids: list[int], seed: int, members: int) -> None:
    torch.manual_seed(seed)
    critic, actor = EnsembleMLP(members, 12, (8, 8), 3), CategoricalPolicy(12, 3, (8, 8))
    idx = torch.tensor(ids)
    x = torch.eye(12)[idx]
    tab = tabular_index(idx)
    calls: tuple[tuple[torch.nn.Module, Callable[[TabularIndex | None], torch.Tensor]], ...] = (
        (critic, lambda t: critic(x, tabular=t)),
        (actor, lambda t: actor(x, tabular=t)),
    )
    for net, call in calls:
        outs, grads = [], []
        for t in (None, tab):
            net.zero_grad()
            out = call(t)
            (out * torch.linspace(-1, 1, out.numel()).reshape(out.shape)).sum().backward()  # type: ignore[no-untyped-call]
            outs.append(out.detach())
            grads.append([p.grad.clone() for p in net.parameters()])  # type: ignore[union-attr]
        # The forward is a lookup of the same numbers; gradients are summed in another order (rounding only).
        torch.testing.assert_close(outs[1], outs[0], rtol=0, atol=1e-6)
        for g_tab, g_dense in zip(grads[1], grads[0], strict=True):
            torch.testing.assert_close(g_tab, g_dense, rtol=1e-5, atol=1e-6)


def _dataset(one_hot: bool, n: int = 300, d: int = 6) -> TransitionDataset:
    rng = np.random.default_rng(0)
    eye = np.eye(d, dtype=np.float32)
    obs, nobs = eye[rng.integers(0, d, n)], eye[rng.integers(0, d, n)]
    if not one_hot:
        obs = obs * 0.5
    return TransitionDataset(
        observations=obs,
        actions=rng.integers(0, 3, n),
        rewards=rng.standard_normal(n).astype(np.float32),
        next_observations=nobs,
        terminations=rng.random(n) < 0.1,
        truncations=np.zeros(n, bool),
    )


def test_tensor_data_carries_state_ids_only_for_one_hot_data_when_asked() -> None:
    data = TensorData.from_dataset(_dataset(True), one_hot_index=True)
    assert data.observation_index is not None and data.next_observation_index is not None
    batch = data.gather(torch.tensor([3, 0, 3]))
    assert batch.observation_index is not None
    assert batch.observations.argmax(1).tolist() == batch.observation_index.tolist()
    assert TensorData.from_dataset(_dataset(True)).observation_index is None  # not asked
    assert TensorData.from_dataset(_dataset(False), one_hot_index=True).observation_index is None  # not one-hot
    with pytest.raises(ValueError, match="observation_index has 2 rows, expected 300"):
        TensorData(data.observations, data.actions, data.rewards,
                   data.next_observations, data.terminations, data.truncations,
                   observation_index=torch.zeros(2, dtype=torch.int64),
                   next_observation_index=torch.zeros(2, dtype=torch.int64))  # fmt: skip


def _learner(tabular: bool) -> AWACLearner:
    cfg = AWACConfig(hidden_sizes=(16, 16), batch_size=64, tabular_inputs=tabular)
    return AWACLearner(gym.spaces.Box(0, 1, (6,), np.float32), gym.spaces.Discrete(3), cfg, seed=3)


def test_awac_tabular_update_matches_the_dense_update() -> None:
    data = TensorData.from_dataset(_dataset(True), one_hot_index=True)
    dense, tab = _learner(False), _learner(True)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(20):
        m_dense = dense.update(data.sample(64, rng_a))
        m_tab = tab.update(data.sample(64, rng_b))
    assert m_dense.keys() == m_tab.keys()
    for key in m_dense:
        assert m_tab[key] == pytest.approx(m_dense[key], rel=1e-4, abs=1e-5), key
    for p_dense, p_tab in zip(dense.actor.parameters(), tab.actor.parameters(), strict=True):
        torch.testing.assert_close(p_tab, p_dense, rtol=1e-4, atol=1e-5)


def test_awac_tabular_fit_on_data_that_are_not_one_hot_is_the_dense_fit() -> None:
    dense, tab = _learner(False), _learner(True)
    dense.fit(_dataset(False), 10, np.random.default_rng(1))
    tab.fit(_dataset(False), 10, np.random.default_rng(1))
    for p_dense, p_tab in zip(dense.critic.parameters(), tab.critic.parameters(), strict=True):
        assert torch.equal(p_tab, p_dense)  # no state ids: the dense path, bit for bit


def test_tabular_inputs_is_off_by_default_and_in_the_config() -> None:
    assert AWACConfig().tabular_inputs is False
    assert dataclasses.replace(AWACConfig(), tabular_inputs=True).tabular_inputs is True
