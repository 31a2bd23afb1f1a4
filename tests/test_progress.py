"""What a user watches while a model trains: the progress bar and the TensorBoard scalars of every feature."""

from pathlib import Path

import numpy as np
import pytest

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3
from test_gcmr import GCMR
from test_hier_td3 import GUIDED, PRESETS

EVERYTHING = {**GCMR, **GUIDED, **PRESETS["aclg"]}
"""ACLG guidance with every GCMR component, each starting within the first 200 steps."""

TENSORBOARD_KEYS = (
    "rollout/success_rate",
    "rollout/subgoal_distance",
    "train/low_critic_loss",
    "train/low_actor_loss",
    "train/high_critic_loss",
    "train/high_actor_loss",
    "train/adjacency_loss",
    "train/landmark_loss",
    "train/gradient_penalty",
    "train/osrp_loss",
    "train/dynamics_nll",
    "train/dynamics_holdout_mse",
    "train/relabel_shift",
)


def test_learn_shows_a_progress_bar(capsys: pytest.CaptureFixture) -> None:
    """HierarchicalTD3 adds its landmark and dynamics callbacks in ``_init_callback``: the bar must survive that."""
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**EVERYTHING, "gcmr_start_step": 150})
    model.learn(160, progress_bar=True)
    assert model.num_timesteps == 160
    assert model.last_dynamics_fit == 150 and model.landmark_graph.n_landmarks > 0  # the model's callbacks ran
    assert "160/160" in capsys.readouterr().out  # the bar ran to the end


def test_tensorboard_gets_the_success_rate_the_subgoal_distance_and_every_loss(tmp_path: Path) -> None:
    pytest.importorskip(
        "tensorboard", reason="tensorboard is not installed (pip install tensorboard): it writes and reads the event file"
    )
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **EVERYTHING, tensorboard_log=str(tmp_path))
    model.learn(300, log_interval=1, tb_log_name="run")  # a dump after every 20-step episode
    (run,) = tmp_path.iterdir()
    events = EventAccumulator(str(run))
    events.Reload()
    logged = set(events.Tags()["scalars"])
    missing = [key for key in TENSORBOARD_KEYS if key not in logged]
    assert not missing, f"not in TensorBoard: {missing}; logged: {sorted(logged)}"
    for key in TENSORBOARD_KEYS:
        assert np.isfinite(events.Scalars(key)[-1].value), key
