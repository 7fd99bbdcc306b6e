"""TransitionDataset validation, operations, persistence; collect() on single and vector envs."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shiftrl.data import RandomPolicy, TransitionDataset, collect
from shiftrl.evaluation import evaluate, longest_run, per_thousand


def make(n: int = 6, obs_dim: int = 3, seed: int = 0, **over: object) -> TransitionDataset:
    rng = np.random.default_rng(seed)
    cols: dict[str, object] = {
        "observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "actions": rng.integers(0, 4, size=n),
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "terminations": np.zeros(n, dtype=bool),
        "truncations": np.zeros(n, dtype=bool),
    }
    cols.update(over)
    return TransitionDataset(**cols)  # type: ignore[arg-type]


# ----------------------------------------------------------------- validation
def test_repr_shows_shapes() -> None:
    ds = make(5, episode_ids=np.array([0, 0, 1, 1, 1]), infos={"collision": np.zeros(5, bool)})
    assert repr(ds) == (
        "TransitionDataset(n=5, observations=float32[5, 3], actions=int64[5], rewards=float32[5], "
        "next_observations=float32[5, 3], terminations=bool[5], truncations=bool[5], "
        "episode_ids=int64[5] (2 episodes), infos={collision: bool[5]})"
    )


def test_nan_reward_names_field_and_index() -> None:
    r = np.zeros(6, np.float32)
    r[4] = np.nan
    with pytest.raises(ValueError, match=re.escape("rewards: non-finite value at index 4 (got")):
        make(rewards=r)


def test_inf_observation_names_first_bad_row() -> None:
    o = np.zeros((6, 3), np.float32)
    o[2, 1] = np.inf
    o[5, 0] = np.nan
    with pytest.raises(ValueError, match=re.escape("observations: non-finite value at index 2")):
        make(observations=o)


def test_length_mismatch() -> None:
    with pytest.raises(ValueError, match=re.escape("rewards: expected length 6 (as observations), got length 5")):
        make(rewards=np.zeros(5, np.float32))


def test_next_observation_shape_and_dtype() -> None:
    with pytest.raises(ValueError, match=re.escape("next_observations: expected shape (6, 3) (as observations)")):
        make(next_observations=np.zeros((6, 4), np.float32))
    with pytest.raises(ValueError, match=re.escape("next_observations: expected dtype float32 (as observations)")):
        make(next_observations=np.zeros((6, 3), np.float64))


def test_action_space_checks_range() -> None:
    a = np.array([0, 1, 2, 3, 7, 1])
    with pytest.raises(ValueError, match=re.escape("actions: value 7 at index 4 is outside Discrete(4)")):
        make(actions=a, action_space=gym.spaces.Discrete(4))
    box = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    acts = np.zeros((6, 2), np.float32)
    acts[3, 1] = 1.5
    with pytest.raises(ValueError, match=re.escape("actions: [0.0, 1.5] at index 3 is outside the action space")):
        make(actions=acts, action_space=box)


def test_empty_only_when_asked() -> None:
    with pytest.raises(ValueError, match=re.escape("dataset is empty (0 transitions)")):
        make(0)
    assert len(make(0, allow_empty=True)) == 0


def test_flags_must_be_boolean() -> None:
    with pytest.raises(TypeError, match=re.escape("terminations: expected booleans, got dtype float64")):
        make(terminations=np.zeros(6))


def test_frozen_and_copied() -> None:
    obs = np.zeros((6, 3), np.float32)
    ds = make(observations=obs)
    obs[0, 0] = 5.0  # the caller's array is theirs
    assert ds.observations[0, 0] == 0.0
    with pytest.raises(ValueError):
        ds.observations[0, 0] = 1.0
    with pytest.raises(AttributeError):
        ds.rewards = np.zeros(6)  # type: ignore[misc]


# ------------------------------------------------------------------ operations
def test_subset_sample_with_rewards() -> None:
    ds = make(10)
    sub = ds.subset(np.array([3, 1]))
    assert np.array_equal(sub.observations, ds.observations[[3, 1]])
    ds2 = ds.with_rewards(np.arange(10, dtype=np.float32))
    assert np.array_equal(ds2.rewards, np.arange(10)) and not np.array_equal(ds.rewards, ds2.rewards)
    a = ds.sample(4, np.random.default_rng(3))
    b = ds.sample(4, np.random.default_rng(3))
    assert a == b and len(a) == 4
    with pytest.raises(IndexError, match="subset: index 10 out of range for a dataset of 10 transitions"):
        ds.subset([10])
    with pytest.raises(ValueError, match=re.escape("with_rewards: expected shape (10,), got (9,)")):
        ds.with_rewards(np.zeros(9))


def test_concat_offsets_episode_ids_and_checks_layout() -> None:
    a = make(3, episode_ids=np.array([0, 0, 1]))
    b = make(2, seed=1, episode_ids=np.array([0, 1]))
    c = a.concat(b)
    assert c.episode_ids is not None and c.episode_ids.tolist() == [0, 0, 1, 2, 3]
    assert len(list(c.episodes())) == 4
    with pytest.raises(ValueError, match=re.escape("concat: dataset 1 has observation shape (4,), expected (3,)")):
        a.concat(make(2, obs_dim=4))


def test_episodes_without_ids_split_at_ends() -> None:
    term = np.array([0, 1, 0, 0, 0, 0], bool)
    trunc = np.array([0, 0, 0, 1, 0, 0], bool)
    ds = make(terminations=term, truncations=trunc)
    assert [len(e) for e in ds.episodes()] == [2, 2, 2]
    assert ds.episode_boundaries().tolist() == [0, 2, 4, 6]


# ----------------------------------------------------------------- persistence
def test_save_load_round_trip(tmp_path: Path) -> None:
    ds = make(7, episode_ids=np.arange(7), infos={"collision": np.arange(7) % 2 == 0})
    path = ds.save(tmp_path / "d.npz")
    back = TransitionDataset.load(path)
    assert back == ds and back.infos["collision"].dtype == np.bool_
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temp litter


def test_load_truncated_and_foreign_files(tmp_path: Path) -> None:
    path = make(50).save(tmp_path / "d.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=re.escape("cut.npz: corrupt or truncated dataset file")):
        TransitionDataset.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match=re.escape("foreign.npz: not a shiftrl TransitionDataset file")):
        TransitionDataset.load(tmp_path / "foreign.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ValueError, match=re.escape("text.npz: corrupt or")):
        TransitionDataset.load(tmp_path / "text.npz")


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 40),
    obs_dim=st.integers(1, 5),
    cut=st.integers(0, 40),
    seed=st.integers(0, 2**16),
)
def test_concat_of_subsets_is_identity(n: int, obs_dim: int, cut: int, seed: int) -> None:
    ds = make(n, obs_dim=obs_dim, seed=seed)
    cut = min(cut, n)
    again = ds.subset(slice(0, cut)).concat(ds.subset(slice(cut, n)))
    assert again == ds


# --------------------------------------------------------------------- collect
def test_collect_single_env_is_reproducible() -> None:
    env = gym.make("CartPole-v1")
    a = collect(env, RandomPolicy(env.action_space, np.random.default_rng(0)), 200, np.random.default_rng(1))
    b = collect(env, RandomPolicy(env.action_space, np.random.default_rng(0)), 200, np.random.default_rng(1))
    assert a == b and len(a) == 200
    for ep in a.episodes():
        # within an episode, s' of step t is s of step t+1; only the last step may end it
        assert np.array_equal(ep.observations[1:], ep.next_observations[:-1])
        assert not (ep.terminations[:-1] | ep.truncations[:-1]).any()


def test_collect_vector_env_uses_final_obs() -> None:
    venv = gym.vector.SyncVectorEnv(
        [lambda: gym.make("CartPole-v1")] * 3, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    ds = collect(venv, RandomPolicy(venv.single_action_space, np.random.default_rng(0)), 301, np.random.default_rng(2))
    assert len(ds) == 301
    for ep in ds.episodes():
        assert np.array_equal(ep.observations[1:], ep.next_observations[:-1])
        if ep.terminations[-1]:
            # a terminal CartPole state is out of bounds: the reset observation would not be
            assert abs(ep.next_observations[-1, 2]) > 0.2 or abs(ep.next_observations[-1, 0]) > 2.4


def test_collect_rejects_next_step_autoreset() -> None:
    venv = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 2)
    with pytest.raises(ValueError, match=re.escape("collect: a VectorEnv must use AutoresetMode.SAME_STEP")):
        collect(
            venv,
            RandomPolicy(venv.single_action_space, np.random.default_rng(0)),
            10,
            np.random.default_rng(0),
        )


def test_evaluate_counts_full_episodes() -> None:
    env = gym.make("CartPole-v1")
    res = evaluate(env, lambda o: np.zeros(len(o), np.int64), 3, np.random.default_rng(0))
    assert len(res.returns) == 3 and (res.returns == res.lengths).all()  # CartPole: +1 per step
    venv = gym.vector.SyncVectorEnv(
        [lambda: gym.make("CartPole-v1")] * 2, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    res2 = evaluate(venv, lambda o: np.zeros(len(o), np.int64), 5, np.random.default_rng(0))
    assert len(res2.returns) == 5


# ---------------------------------------------------------------------------------------------- safety metrics
def test_longest_run_by_hand() -> None:
    flags = np.array([1, 1, 0, 1, 1, 1, 1, 0, 1], dtype=bool)
    episodes = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2])
    # Runs: 2 (episode 0), 1 (episode 0, cut by the episode change), 3 (episode 1), 1 (episode 2).
    assert longest_run(flags, episodes) == 3
    assert longest_run(flags, np.zeros(9, dtype=np.int64)) == 4  # one episode: indices 3-6 join
    assert longest_run(np.zeros(4, dtype=bool), np.arange(4)) == 0
    assert longest_run(np.zeros(0, dtype=bool), np.zeros(0, dtype=np.int64)) == 0
    with pytest.raises(ValueError, match="one shape"):
        longest_run(flags, episodes[:3])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 3)), max_size=40))
def test_longest_run_equals_a_plain_loop(rows: list[tuple[bool, int]]) -> None:
    episodes = np.cumsum([e for _, e in rows]) if rows else np.zeros(0, dtype=np.int64)  # contiguous episode ids
    best = run = 0
    for i, (flag, _) in enumerate(rows):
        run = (run + 1 if i and episodes[i] == episodes[i - 1] else 1) if flag else 0
        best = max(best, run)
    assert longest_run(np.array([f for f, _ in rows], dtype=bool), episodes) == best


def test_per_thousand() -> None:
    assert per_thousand(3, 1500) == 2.0 and per_thousand(0, 0) == 0.0
    with pytest.raises(ValueError, match="count >= 0"):
        per_thousand(-1, 10)


def _rebuilt(d: TransitionDataset) -> TransitionDataset:
    """The same columns through the checking, copying constructor."""
    return TransitionDataset(
        observations=d.observations,
        actions=d.actions,
        rewards=d.rewards,
        next_observations=d.next_observations,
        terminations=d.terminations,
        truncations=d.truncations,
        episode_ids=d.episode_ids,
        infos=dict(d.infos),
        allow_empty=True,
    )


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 12), m=st.integers(1, 12), seed=st.integers(0, 1000), data=st.data())
def test_derived_datasets_equal_constructed_ones_and_are_frozen(n: int, m: int, seed: int, data: st.DataObject) -> None:
    # subset / concat / with_rewards skip the constructor's checks and copies (their inputs passed them already);
    # the result must be the dataset the constructor would build, and just as immutable.
    a, b = make(n, seed=seed), make(m, seed=seed + 1)
    idx = np.array(data.draw(st.lists(st.integers(0, n - 1), max_size=10)), dtype=np.int64)
    rewards = np.arange(n, dtype=np.float64)
    for derived in (a.concat(b), a.subset(idx), a.subset(slice(1, None, 2)), a.with_rewards(rewards)):
        assert derived == _rebuilt(derived)
        for col in (derived.observations, derived.rewards, derived.terminations, *derived.infos.values()):
            assert not col.flags.writeable and col.flags.c_contiguous
        assert derived.rewards.dtype == np.float32 and derived.observations.dtype == np.float32
    relabelled = a.with_rewards(rewards)
    rewards[0] = 99.0  # the caller's array stays the caller's: the dataset holds its own copy
    assert relabelled.rewards[0] == 0.0


def test_with_rewards_checks_the_new_rewards() -> None:
    d = make(4)
    with pytest.raises(ValueError, match=r"rewards: non-finite value at index 2"):
        d.with_rewards(np.array([0.0, 1.0, np.nan, 2.0]))
    with pytest.raises(ValueError, match=r"with_rewards: expected shape \(4,\), got \(3,\)"):
        d.with_rewards(np.zeros(3))
    with pytest.raises(ValueError, match="rewards: expected a numeric array"):
        d.with_rewards(np.array(["a", "b", "c", "d"]))
