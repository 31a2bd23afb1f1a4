"""Save and load faults: zips and buffers that do not fit, concurrent saves, loads through SB3's TD3."""

import multiprocessing
import os
import zipfile

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.env_util import make_vec_env

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3

SMALL = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=8, high_batch_size=8, subgoal_freq=5, learning_starts=10, seed=0)


def _without(source, target, entry: str) -> None:
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            if name != entry:
                dst.writestr(name, src.read(name))


def test_a_zip_with_a_missing_entry_names_it(tmp_path) -> None:
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL).save(tmp_path / "model.zip")
    for entry in ("policy.pth", "policy.low.critic_optimizer.pth"):
        _without(tmp_path / "model.zip", tmp_path / "broken.zip", entry)
        with pytest.raises(ValueError, match=f"lacks the entries {entry}: the file is incomplete"):
            HierarchicalTD3.load(tmp_path / "broken.zip")


def test_a_file_object_is_checked_like_a_path(tmp_path) -> None:
    TD3("MlpPolicy", "Pendulum-v1", buffer_size=10).save(tmp_path / "td3.zip")
    with open(tmp_path / "td3.zip", "rb") as file, pytest.raises(ValueError, match="td3.zip was not saved by HierarchicalTD3"):
        HierarchicalTD3.load(file)
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    model.save(tmp_path / "model.zip")
    with open(tmp_path / "model.zip", "rb") as file:
        loaded = HierarchicalTD3.load(file, env=PlaneGoalEnv())
    assert loaded.subgoal_freq == 5


def test_sb3_td3_load_of_a_hierarchical_zip_points_to_hierarchical_td3(tmp_path) -> None:
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL).save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match=r"loads with sb3_hrl.HierarchicalTD3.load\(path\), not with SB3's TD3.load"):
        TD3.load(tmp_path / "model.zip")


class _WideGoalEnv(PlaneGoalEnv):
    """The plane task with a 4-dim observation (a buffer of the 1-dim one does not fit it)."""

    def __init__(self) -> None:
        super().__init__()
        self.observation_space["observation"] = spaces.Box(-np.inf, np.inf, (4,), dtype=np.float64)

    def _obs(self) -> dict:
        obs = super()._obs()
        obs["observation"] = np.repeat(obs["observation"], 4)
        return obs


def test_a_replay_buffer_that_does_not_fit_is_refused_by_name(tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    model.learn(30)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other_c = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**SMALL, "subgoal_freq": 4})
    with pytest.raises(ValueError, match="does not fit this model: subgoal_freq 5 in the buffer but 4 in this model"):
        other_c.load_replay_buffer(tmp_path / "buffer.pkl")
    other_env = HierarchicalTD3("MultiInputPolicy", _WideGoalEnv(), **SMALL)
    with pytest.raises(ValueError, match="observation size 1 in the buffer but 4 in this model"):
        other_env.load_replay_buffer(tmp_path / "buffer.pkl")


def test_a_buffer_from_one_env_trains_a_model_of_two(tmp_path) -> None:
    """Rows are stored one per env step, so the number of envs is not part of what a buffer must fit."""
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    model.learn(30)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    two = HierarchicalTD3("MultiInputPolicy", make_vec_env(PlaneGoalEnv, n_envs=2), **SMALL)
    two.load_replay_buffer(tmp_path / "buffer.pkl")
    two.learn(20)
    assert len(two.replay_buffer.low) == 50


def _save_repeatedly(path: str, n: int, errors) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    for _ in range(n):
        try:
            model.save(path)
        except Exception as error:  # reported to the parent, which asserts there were none
            errors.put(repr(error))


def test_two_processes_saving_to_one_path_do_not_collide(tmp_path) -> None:
    context = multiprocessing.get_context("spawn")
    errors = context.Queue()
    path = str(tmp_path / "model.zip")
    workers = [context.Process(target=_save_repeatedly, args=(path, 15, errors)) for _ in range(2)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
    failures = []
    while not errors.empty():
        failures.append(errors.get())
    assert failures == [] and all(worker.exitcode == 0 for worker in workers)
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]
    HierarchicalTD3.load(path)


def test_a_failed_save_leaves_no_temporary_file(tmp_path) -> None:
    (tmp_path / "model.zip").mkdir()
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    with pytest.raises(IsADirectoryError, match="is a directory"):
        model.save(tmp_path / "model.zip")
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]


def test_a_failed_rename_removes_the_temporary_file(tmp_path, monkeypatch) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)

    def fail(source, target) -> None:
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk gone"):
        model.save(tmp_path / "model.zip")
    assert list(tmp_path.iterdir()) == []


def test_predict_with_a_state_of_other_envs_names_the_mismatch() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    obs = {key: np.repeat(value[None], 3, axis=0) for key, value in PlaneGoalEnv().reset(seed=0)[0].items()}
    _, state = model.predict(obs)
    single = {key: value[:1] for key, value in obs.items()}
    with pytest.raises(ValueError, match=r"a state for 3 env\(s\) but observations of 1"):
        model.predict(single, state=state)
    with pytest.raises(ValueError, match=r"episode_start for 2 env\(s\) but observations of 3"):
        model.predict(obs, state=state, episode_start=np.array([True, False]))
