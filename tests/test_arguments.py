"""Integer settings given as floats (YAML and the zoo's --hyperparams read 5e2 as a float)."""

import pytest

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3
from sb3_hrl.arguments import integer_parameters, integral
from sb3_hrl.dynamics import DynamicsEnsemble

FLOATS = dict(
    policy_kwargs=dict(net_arch=[16, 16]),
    learning_starts=2e1,
    buffer_size=1e3,
    high_buffer_size=1e3,
    batch_size=16.0,
    high_batch_size=8.0,
    subgoal_freq=4.0,
    high_train_freq=2.0,
    correction="model",
    gradient_penalty_coef=1.0,
    gradient_penalty_probes=2.0,
    dynamics_start_step=40.0,
    dynamics_train_freq=20.0,
    gcmr_start_step=40.0,
    dynamics_kwargs=dict(hidden_size=16.0, n_members=2.0, max_epochs=2.0, batch_size=32.0, recent_samples=1e2, max_samples=2e2),
    seed=0,
)


def test_integral_floats_train_as_integers(tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **FLOATS)
    model.learn(60)
    assert model.num_timesteps == 60 and model.dynamics.is_trained
    for name in ("learning_starts", "buffer_size", "subgoal_freq", "high_train_freq", "gradient_penalty_probes"):
        assert type(getattr(model, name)) is int, name
    assert type(model.dynamics_kwargs["max_samples"]) is int and type(model.dynamics.n_members) is int
    model.save(tmp_path / "model.zip")
    loaded = HierarchicalTD3.load(tmp_path / "model.zip", env=PlaneGoalEnv(), learning_starts=3e1)
    assert type(loaded.learning_starts) is int and loaded.learning_starts == 30


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(subgoal_freq=2.5), "subgoal_freq"),
        (dict(buffer_size=1e3 + 0.5), "buffer_size"),
        (dict(correction="model", dynamics_kwargs=dict(max_samples=1.5)), r"dynamics_kwargs\['max_samples'\]"),
        (dict(correction="model", dynamics_kwargs=dict(n_members=2.5)), r"dynamics_kwargs\['n_members'\]"),
    ],
)
def test_a_non_integral_float_for_an_integer_setting_is_named(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"{name} must be an integer, got"):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **kwargs)


def test_every_int_annotation_is_found() -> None:
    names = integer_parameters(HierarchicalTD3.__init__)
    assert {"train_freq", "seed", "landmark_batch_size", "dynamics_train_freq"} <= set(names)
    assert not {"tau", "relative_subgoals", "subgoal_range", "dynamics_kwargs"} & set(names)
    assert {"n_members", "max_updates", "patience"} <= set(integer_parameters(DynamicsEnsemble.__init__))
    assert integral("x", 3.0) == 3 and integral("x", True) is True and integral("x", "a") == "a"
