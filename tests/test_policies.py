"""Saved policies: exact round trips, identical actions in another process, one clear error for every bad file."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import shiftrl
from shiftrl.data import TransitionDataset
from shiftrl.learners import AWACConfig, IQLConfig, SACConfig, SACLearner, make_learner
from shiftrl.policies import PolicyFileError, check_spaces, load_policy, policy_bytes, save_policy

OBS = gym.spaces.Box(-1.0, 1.0, shape=(3, 2), dtype=np.float32)
DISCRETE = gym.spaces.Discrete(3, start=1)
BOX = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32))


def _data(action_space: gym.spaces.Space[Any], n: int = 64) -> TransitionDataset:
    rng = np.random.default_rng(0)
    action_space.seed(0)
    obs = rng.uniform(-1, 1, size=(n + 1, 3, 2)).astype(np.float32)
    actions = np.array([action_space.sample() for _ in range(n)])
    return TransitionDataset(
        observations=obs[:-1],
        actions=actions,
        rewards=rng.normal(size=n).astype(np.float32),
        next_observations=obs[1:],
        terminations=np.zeros(n, bool),
        truncations=np.zeros(n, bool),
        action_space=action_space,
    )


def _trained(name: str, action_space: gym.spaces.Space[Any]) -> Any:
    small = {"hidden_sizes": (16, 16), "batch_size": 16}
    if name == "sac":
        learner: Any = SACLearner(OBS, action_space, SACConfig(**small), seed=3)  # type: ignore[arg-type]
    else:
        cfg = AWACConfig(**small) if name == "awac" else IQLConfig(**small)  # type: ignore[arg-type]
        learner = make_learner(name, OBS, action_space, cfg, seed=3)
    learner.fit(_data(action_space), 5, np.random.default_rng(1))
    return learner


CASES = [("awac", DISCRETE), ("awac", BOX), ("iql", DISCRETE), ("sac", BOX)]


@pytest.fixture(scope="module")
def awac_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("policy") / "awac.policy.pt"
    save_policy(
        _trained("awac", DISCRETE),
        path,
        env_id="shiftrl/GridWorld-v0",
        env_kwargs={"layout": "paper:target"},
        metadata={"method": "ours", "seed": 0},
    )
    return path


@pytest.mark.parametrize(("name", "space"), CASES, ids=[f"{n}-{type(s).__name__}" for n, s in CASES])
def test_round_trip_is_exact(tmp_path: Path, name: str, space: gym.spaces.Space[Any]) -> None:
    learner = _trained(name, space)
    path = save_policy(learner, tmp_path / "p.policy.pt", metadata={"run": "x"})
    loaded = load_policy(path)
    assert loaded.algorithm == name and loaded.metadata == {"run": "x"}
    assert loaded.learner.config == learner.config and loaded.action_space == space
    assert loaded.observation_space == OBS
    a, b = learner.state_dict(), loaded.learner.state_dict()
    for net in a["modules"]:
        for key, tensor in a["modules"][net].items():
            assert torch.equal(tensor, b["modules"][net][key]), (net, key)
    assert a["step"] == b["step"] and torch.equal(a["generator"], b["generator"])
    obs = np.random.default_rng(5).uniform(-1, 1, size=(32, 3, 2)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act(obs), learner.act(obs))
    np.testing.assert_array_equal(loaded.act(obs[0]), learner.act(obs[:1])[0])  # one observation, one action
    sampled = loaded.act(obs, deterministic=False, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(sampled, learner.act(obs, deterministic=False, rng=np.random.default_rng(9)))
    # Same learner, same bytes (no time stamps or random ids in the file): reruns write identical policies.
    assert policy_bytes(learner, metadata={"run": "x"}) == path.read_bytes()


def test_another_process_loads_and_acts_identically(tmp_path: Path) -> None:
    # Continuous actions: float32 outputs compared bit for bit, so any difference in the weights would show.
    path = save_policy(_trained("awac", BOX), tmp_path / "box.policy.pt")
    obs = np.random.default_rng(11).uniform(-1, 1, size=(64, 3, 2)).astype(np.float32)
    np.save(tmp_path / "obs.npy", obs)
    script = (
        "import sys, numpy as np, shiftrl\n"
        "p = shiftrl.load_policy(sys.argv[1])\n"
        "print(np.asarray(p.act(np.load(sys.argv[2])), dtype=np.float32).tobytes().hex())\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", script, str(path), str(tmp_path / "obs.npy")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    here = load_policy(path).act(obs)
    assert res.stdout.strip() == here.astype(np.float32).tobytes().hex()
    assert np.unique(here[:, 0]).size > 1  # the comparison is not between two constant policies


def test_policy_is_usable_as_a_data_policy(awac_file: Path) -> None:
    policy = shiftrl.load_policy(awac_file)
    assert policy.env_id == "shiftrl/GridWorld-v0" and policy.env_kwargs == {"layout": "paper:target"}
    obs = np.zeros((4, 3, 2), np.float32)
    assert policy(obs).shape == (4,) and set(policy(obs).tolist()) <= {1, 2, 3}


@settings(max_examples=25, deadline=None)
@given(fraction=st.floats(0.0, 0.999))
def test_every_truncation_is_one_clear_error(
    awac_file: Path, tmp_path_factory: pytest.TempPathFactory, fraction: float
) -> None:
    raw = awac_file.read_bytes()
    cut = tmp_path_factory.mktemp("cut") / "cut.policy.pt"
    cut.write_bytes(raw[: int(len(raw) * fraction)])
    with pytest.raises(PolicyFileError, match=r"cut\.policy\.pt: (truncated or corrupt|not a shiftrl) policy file"):
        load_policy(cut)


def test_foreign_files_and_other_learners(awac_file: Path, tmp_path: Path) -> None:
    with pytest.raises(PolicyFileError, match=re.escape("missing.pt: no such policy file")):
        load_policy(tmp_path / "missing.pt")
    _data(DISCRETE).save(tmp_path / "data.npz")
    with pytest.raises(PolicyFileError, match=re.escape("data.npz: not a shiftrl policy file")):
        load_policy(tmp_path / "data.npz")
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(PolicyFileError, match=re.escape("run.json: not a shiftrl policy file")):
        load_policy(tmp_path / "run.json")
    with pytest.raises(PolicyFileError, match=re.escape("awac.policy.pt: a awac policy, expected a iql policy")):
        load_policy(awac_file, algorithm="iql")

    def rewritten(change: dict[str, Any], name: str) -> Path:
        payload = torch.load(awac_file, weights_only=True)
        header = json.loads(payload["header"])
        header.update(change)
        payload["header"] = json.dumps(header)
        path = tmp_path / name
        torch.save(payload, path)
        return path

    with pytest.raises(PolicyFileError, match="policy format 'shiftrl-policy/0', expected 'shiftrl-policy/1'"):
        load_policy(rewritten({"format": "shiftrl-policy/0"}, "old.pt"))
    with pytest.raises(PolicyFileError, match="policy of an unknown learner 'dqn'"):
        load_policy(rewritten({"algorithm": "dqn"}, "dqn.pt"))
    # An IQL header over AWAC weights: the networks do not match, and the file says so.
    iql = {"algorithm": "iql", "config": json.loads(json.dumps({**IQLConfig(hidden_sizes=(16, 16)).__dict__}))}
    with pytest.raises(PolicyFileError, match="inconsistent iql policy file"):
        load_policy(rewritten(iql, "mixed.pt"))


def test_a_pickle_with_code_is_refused_not_run(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    torch.save({"header": "{}", "payload": Path("x")}, buffer)  # a class outside weights_only's allow-list
    (tmp_path / "evil.pt").write_bytes(buffer.getvalue())
    with pytest.raises(PolicyFileError, match=re.escape("evil.pt: not a shiftrl policy file")):
        load_policy(tmp_path / "evil.pt")


def test_a_failed_write_leaves_the_old_policy(awac_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "p.policy.pt"
    target.write_bytes(awac_file.read_bytes())
    learner = _trained("iql", DISCRETE)

    def boom(*args: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_policy(learner, target)
    monkeypatch.undo()
    assert target.read_bytes() == awac_file.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == ["p.policy.pt"]  # no temp file left behind


def test_check_spaces_names_the_mismatch() -> None:
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match=r"here: observation shape \(3, 2\) does not match"):
        check_spaces(OBS, DISCRETE, env, "here")
    obs4 = gym.spaces.Box(-1, 1, shape=(4,))
    with pytest.raises(ValueError, match=r"here: action space Discrete\(3, start=1\) does not match"):
        check_spaces(obs4, DISCRETE, env, "here")
    check_spaces(obs4, gym.spaces.Discrete(2), env, "here")
