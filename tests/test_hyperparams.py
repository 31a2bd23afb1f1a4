"""The zoo configuration files: generated from the task table, each preset covers every task and builds a model."""

import inspect
from pathlib import Path

import pytest
import yaml

from sb3_hrl import HierarchicalTD3
from sb3_hrl.envs import ALL_TASKS, TASKS, MazeSpec
from sb3_hrl.methods import METHODS
from sb3_hrl.presets import PRESETS, main, preset, render
from sb3_hrl.presets import block as preset_block

HYPERPARAMS = Path(__file__).resolve().parents[1] / "hyperparams"
ZOO_KEYS = {"n_timesteps", "policy", "env_wrapper", "normalize", "n_envs", "frame_stack", "callback"}
ARGUMENTS = set(inspect.signature(HierarchicalTD3.__init__).parameters)
DEFAULTS = {k: p.default for k, p in inspect.signature(HierarchicalTD3.__init__).parameters.items()}
GCMR_ON = dict(correction="model", soft_relabel_norm="batch", critic_updates_per_step=5, gradient_penalty_freq=5)
EXPECTED = {
    "hiro": dict(adjacency_coef=0.0, landmark_loss=None, correction="hiro", gradient_penalty_coef=0.0),
    "hrac": dict(adjacency_coef=20.0, adjacency_factor=1.0, landmark_loss=None, correction="hiro"),
    "higl": dict(adjacency_coef=0.0, landmark_loss="higl", landmark_coef=20.0, correction="hiro"),
    "aclg": dict(landmark_loss="aclg", correction="hiro", rollout_planning_coef=0.0),
    "aclg_bf16": dict(landmark_loss="aclg", correction="hiro", landmark_precision="bfloat16"),
    "gcmr": dict(adjacency_coef=0.0, landmark_loss=None, **GCMR_ON),
    "aclg_gcmr": dict(landmark_loss="aclg", **GCMR_ON),
    "aclg_gcmr_fast": dict(
        landmark_loss="aclg", correction="model", soft_relabel_norm="batch", critic_updates_per_step=1, gradient_penalty_freq=2,
        gradient_penalty_probes=2, rollout_planning_goals=1, rollout_planning_subgoals=1, n_correction_candidates=4,
    ),
    "aclg_gcmr_bf16": dict(landmark_loss="aclg", gcmr_precision="bfloat16", landmark_precision="bfloat16", **GCMR_ON),
    "aclg_gcmr_reference": dict(
        landmark_loss="aclg", target_update="critic", critic_loss="huber", critic_weight_decay=1e-4, policy_delay=5, **GCMR_ON
    ),
    "hier_td3": dict(landmark_loss="aclg", **GCMR_ON),
}


def load(name: str) -> dict:
    return yaml.load((HYPERPARAMS / f"{name}.yml").read_text(), Loader=yaml.UnsafeLoader)


def listed(name: str) -> dict:
    """The blocks of the listed ids (without the ``default`` block that every other id is derived from)."""
    return {env_id: block for env_id, block in load(name).items() if env_id != "default"}


@pytest.mark.parametrize("name", PRESETS)
def test_committed_file_is_the_generated_one(name: str) -> None:
    """The files can never drift from the task table: `python -m sb3_hrl.presets` rewrites them."""
    assert (HYPERPARAMS / f"{name}.yml").read_text() == render(name), "run: python -m sb3_hrl.presets"
    assert load(name) == preset(name), "the YAML text must read back as the generated values"


def test_check_command(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--check"])
    assert exit_info.value.code == 0, capsys.readouterr().out


def test_every_preset_file_is_generated() -> None:
    assert {path.stem for path in HYPERPARAMS.glob("*.yml")} == set(PRESETS)
    assert set(PRESETS.values()) == set(METHODS)


@pytest.mark.parametrize("name", PRESETS)
def test_preset_has_every_task_and_only_known_keys(name: str) -> None:
    config = load(name)
    assert config.pop("default") == {"sb3_hrl_preset": name}
    assert set(config) == set(ALL_TASKS), f"{name}.yml: {set(ALL_TASKS) ^ set(config)}"
    for env_id in ALL_TASKS:
        unknown = set(config[env_id]) - ARGUMENTS - ZOO_KEYS
        assert not unknown, f"{name}.yml/{env_id}: {unknown} are not HierarchicalTD3 arguments"
        assert config[env_id]["n_timesteps"] > 0 and config[env_id]["policy"] == "MultiInputPolicy"


def test_overrides_name_presets_and_arguments() -> None:
    for env_id, task in ALL_TASKS.items():
        for method, values in task.method_overrides.items():
            assert method in METHODS, (env_id, method)
            assert set(values) <= ARGUMENTS | {"n_timesteps"}, (env_id, method)


def kwargs_of(block: dict) -> dict:
    kwargs = {k: v for k, v in block.items() if k not in ZOO_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])  # the zoo's convention for this key
    return kwargs


@pytest.mark.parametrize("name", PRESETS)
def test_preset_selects_its_method_and_builds(name: str) -> None:
    for env_id, block in listed(name).items():
        kwargs = kwargs_of(block)
        for key, value in EXPECTED[name].items():
            assert kwargs.get(key, DEFAULTS[key]) == value, (name, env_id, key)
        small = {k: v for k, v in kwargs.items() if "buffer_size" not in k}
        model = HierarchicalTD3(block["policy"], env_id, buffer_size=10, high_buffer_size=10, **small)
        assert model.subgoal_freq == ALL_TASKS[env_id].hyperparams.subgoal_freq
        model.env.close()


def test_gcmr_presets_carry_the_task_values() -> None:
    """delta_sg, lambda_gp and lambda_osrp per task, as the GCMR scripts set them."""
    expected = {
        "PointMazeU-v0": (20.0, 1.0, 5e-5),
        "AntMazeU-v0": (20.0, 1.0, 5e-4),
        "AntMazeW-v0": (10.0, 1.0, 5e-4),
        "AntMazeBottleneck-v0": (20.0, 10.0, 5e-3),
        "AntMazeLargeU-v0": (30.0, 1.0, 5e-4),
        "FetchPushGoal-v0": (10.0, 0.01, 5e-5),
    }
    config = load("aclg_gcmr")
    for env_id, values in expected.items():
        block = config[env_id]
        assert (block["soft_relabel_shift"], block["gradient_penalty_coef"], block["rollout_planning_coef"]) == values


def test_maze_values_of_the_earlier_presets_are_kept() -> None:
    """The values the U-maze presets had before they were generated (the ant's noise, HIGL's and HRAC's settings)."""
    for name in PRESETS:
        for env_id, block in listed(name).items():
            task = ALL_TASKS[env_id]
            if isinstance(task.env, MazeSpec):
                assert block["low_noise_sigma"] == (1.0 if task.env.robot == "point" else 0.033)
                assert block["subgoal_range"] == 10.0 and block["subgoal_freq"] == 10
                assert ("env_wrapper" in block) == (env_id != "AntMazeBottleneck-v0")
    assert load("hrac")["AntMazeU-v0"]["adjacency_factor"] == 1.0
    higl = load("higl")
    assert (higl["PointMazeU-v0"]["landmark_shift"], higl["PointMazeU-v0"]["n_coverage_landmarks"]) == (0.5, 20)
    assert (higl["AntMazeU-v0"]["n_timesteps"], higl["AntMazeU-v0"]["adjacency_factor"]) == (1_000_000, 0.5)
    assert load("aclg")["PointMazeU-v0"]["adjacency_factor"] == 0.7


def test_default_configuration_is_aclg_gcmr() -> None:
    assert listed("hier_td3") == listed("aclg_gcmr")
    assert preset_block("PointMaze_Open-v3", "hier_td3") == preset_block("PointMaze_Open-v3", "aclg_gcmr")


@pytest.mark.parametrize(("name", "precisions"), [("aclg_bf16", 1), ("aclg_gcmr_bf16", 2)])
def test_bf16_preset_changes_only_the_precision(name: str, precisions: int) -> None:
    """A bf16 preset is its method's preset, value for value, with its precisions set: the same method, faster
    arithmetic."""
    fast, plain = load(name), load(PRESETS[name])
    for env_id in TASKS:
        changed = {k: v for k, v in fast[env_id].items() if v != plain[env_id].get(k)}
        assert changed == dict.fromkeys(changed, "bfloat16") and len(changed) == precisions
        assert all(key.endswith("_precision") for key in changed)
        assert {k: v for k, v in fast[env_id].items() if k not in changed} == plain[env_id]


def test_reference_preset_runs_the_reference_code_with_its_raw_units() -> None:
    """What the control preset changes against aclg_gcmr, per task: the code's settings everywhere, its raw-unit
    noise converted where our actions or subgoals are scaled (ant torques 1/30, maze subgoals 1/10)."""
    reference, default = load("aclg_gcmr_reference"), load("aclg_gcmr")
    ant, point = reference["AntMazeU-v0"], reference["PointMazeU-v0"]
    assert ant["dynamics_kwargs"]["target"] == "segment" and ant["dynamics_kwargs"]["sample_noise"] == "uniform"
    assert ant["dynamics_kwargs"]["max_updates"] is None and ant["gradient_penalty_bound_scale"] == 1 / 2048
    assert ant["gradient_penalty_probe_scale"] == pytest.approx(1 / 30) and ant["target_policy_noise"] == pytest.approx(0.2 / 30)
    assert point["high_target_policy_noise"] == pytest.approx(0.02) and "gradient_penalty_probe_scale" not in point
    # gymnasium-robotics' mazes: the same shares of their (derived) subgoal range and of the ant's torques.
    assert reference["PointMaze_UMaze-v3"]["high_target_policy_noise"] == pytest.approx(0.02)
    assert reference["AntMaze_UMaze-v5"]["gradient_penalty_probe_scale"] == pytest.approx(1 / 30)
    fetch = reference["FetchPushGoal-v0"]
    assert fetch["high_target_policy_noise"] == default["FetchPushGoal-v0"]["high_target_policy_noise"]
    for env_id in TASKS:
        shared = {k: v for k, v in default[env_id].items() if k in reference[env_id]}
        assert {k for k, v in shared.items() if reference[env_id][k] != v} <= {
            "critic_loss", "policy_delay", "target_policy_noise", "target_noise_clip", "high_target_policy_noise",
            "high_target_noise_clip",
        }, env_id
