"""
RL-Zoo3 integration: the start-up hook, the registered algorithm, the shipped config and the
evaluation goal, up to a short ``rl_zoo3.train`` + ``rl_zoo3.enjoy`` run.

Every check but the sampler's runs in a fresh interpreter started in a temporary directory,
so it sees the installed package, ``.pth`` hook included, exactly as a user does, and never
the source tree that ``python -m pytest`` puts on ``sys.path``: reinstall after editing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest


ENV_ID = "PointMazeU-v0"


def run_python(
    cwd: Path, *args: str, env: dict[str, str] | None = None, timeout: float = 300, with_stderr: bool = False
) -> str:
    """Run ``python *args`` in ``cwd``; fail with its output unless it exits 0; return stdout (and stderr after it)."""
    result = subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert result.returncode == 0, f"python {' '.join(args)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return f"{result.stdout}\n{result.stderr}" if with_stderr else result.stdout


def run_json(cwd: Path, script: str, env: dict[str, str] | None = None) -> dict:
    """Run ``script``, which prints one JSON object as its last line, and return that object."""
    stdout = run_python(cwd, "-c", textwrap.dedent(script), env=env)
    return json.loads(stdout.strip().splitlines()[-1])


def test_startup_hook_is_installed_and_cheap(tmp_path: Path) -> None:
    result = run_json(
        tmp_path,
        """
        import json, sys
        from zoo_plugin.hook import PostImportFinder
        print(json.dumps({
            "installed": any(isinstance(finder, PostImportFinder) for finder in sys.meta_path),
            "heavy": sorted({"torch", "stable_baselines3", "rl_zoo3", "sb3_hrl"} & set(sys.modules)),
        }))
        """,
    )
    assert result == {"installed": True, "heavy": []}


def test_zoo_modules_are_patched(tmp_path: Path) -> None:
    result = run_json(
        tmp_path,
        """
        import json
        import rl_zoo3, rl_zoo3.utils, rl_zoo3.hyperparams_opt
        import sb3_hrl
        print(json.dumps({
            "algo": rl_zoo3.utils.ALGOS.get("hier_td3") is sb3_hrl.HierarchicalTD3,
            "reexported": rl_zoo3.ALGOS is rl_zoo3.utils.ALGOS
            and rl_zoo3.create_test_env is rl_zoo3.utils.create_test_env,
            "sampler": rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["hier_td3"].__name__,
            "converter": rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER["hier_td3"].__name__,
        }))
        """,
    )
    assert result == {
        "algo": True,
        "reexported": True,
        "sampler": "sample_hier_td3_params",
        "converter": "convert_hier_td3_params",
    }
    assert "hier_td3" in run_python(tmp_path, "-m", "rl_zoo3.train", "--help")


def test_patches_are_idempotent(tmp_path: Path) -> None:
    result = run_json(
        tmp_path,
        """
        import importlib, json
        import rl_zoo3.exp_manager, rl_zoo3.utils
        import zoo_plugin.hook
        zoo_plugin.hook.install()
        importlib.reload(rl_zoo3.utils)
        init = rl_zoo3.exp_manager.ExperimentManager.__init__
        create_test_env = rl_zoo3.utils.create_test_env
        print(json.dumps({
            "algo": "hier_td3" in rl_zoo3.utils.ALGOS,
            "single_init_wrap": not hasattr(init.__wrapped__, "__wrapped__"),
            "single_test_env_wrap": not hasattr(create_test_env.__wrapped__, "__wrapped__"),
        }))
        """,
    )
    assert result == {"algo": True, "single_init_wrap": True, "single_test_env_wrap": True}


def test_broken_sb3_hrl_leaves_zoo_usable(tmp_path: Path) -> None:
    shadow = tmp_path / "shadow" / "sb3_hrl"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('simulated breakage')\n")
    env = {**os.environ, "PYTHONPATH": str(shadow.parent)}
    script = "import json, rl_zoo3.exp_manager, rl_zoo3.utils; print(json.dumps(sorted(rl_zoo3.utils.ALGOS)))"
    result = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    algos = json.loads(result.stdout.strip().splitlines()[-1])
    assert "td3" in algos and "hier_td3" not in algos
    assert result.stderr.count("simulated breakage") == 1


@pytest.mark.parametrize("value", ["1", "0"])
def test_flush_denormal_env_reaches_every_torch_thread(tmp_path: Path, value: str) -> None:
    """``SB3_HRL_FLUSH_DENORMAL=1`` zeroes denormal results on the main thread and on the intra-op threads."""
    script = """
        import json, torch, rl_zoo3.utils
        torch.set_num_threads(2)
        tiny = torch.full((1 << 17,), 1e-20).mul(1e-19)  # 1e-39: denormal; long enough to be split over threads
        print(json.dumps({"zeros": int((tiny == 0).sum()), "n": tiny.numel(), "algos": "hier_td3" in rl_zoo3.utils.ALGOS}))
    """
    result = run_json(tmp_path, script, env={**os.environ, "SB3_HRL_FLUSH_DENORMAL": value})
    assert result["algos"]
    assert result["zeros"] == (result["n"] if value == "1" else 0)


def test_bad_flush_denormal_value_is_named(tmp_path: Path) -> None:
    env = {**os.environ, "SB3_HRL_FLUSH_DENORMAL": "yes"}
    result = subprocess.run(
        [sys.executable, "-c", "import rl_zoo3.utils; print('hier_td3' in rl_zoo3.utils.ALGOS)"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert result.returncode == 0 and result.stdout.strip() == "True", result.stderr
    assert "SB3_HRL_FLUSH_DENORMAL='yes': use 1" in result.stderr


def test_hier_td3_reads_the_shipped_config(tmp_path: Path) -> None:
    result = run_json(
        tmp_path,
        f"""
        import argparse, json
        from pathlib import Path
        from rl_zoo3.exp_manager import ExperimentManager
        import zoo_plugin.patches

        def config(algo, **kwargs):
            return ExperimentManager(argparse.Namespace(), algo, "{ENV_ID}", "logs", **kwargs).config

        print(json.dumps({{
            "shipped": config("hier_td3") == str(zoo_plugin.patches.HIER_TD3_CONFIG),
            "exists": zoo_plugin.patches.HIER_TD3_CONFIG.is_file(),
            "explicit": config("hier_td3", config="mine.yml"),
            "other_algo": Path(config("td3")).parent.parent.name,
        }}))
        """,
    )
    assert result == {"shipped": True, "exists": True, "explicit": "mine.yml", "other_algo": "rl_zoo3"}


def test_evaluation_envs_use_the_evaluation_goal(tmp_path: Path) -> None:
    result = run_json(
        tmp_path,
        f"""
        import argparse, json
        from rl_zoo3.exp_manager import ExperimentManager
        from rl_zoo3.utils import create_test_env

        def evaluate(env):
            return env.get_attr("evaluate")[0]

        def test_env(**kwargs):
            return create_test_env("{ENV_ID}", should_render=False, hyperparams={{}}, **kwargs)

        def manager_envs(algo, **kwargs):
            manager = ExperimentManager(argparse.Namespace(), algo, "{ENV_ID}", "logs", verbose=0, **kwargs)
            return [evaluate(manager.create_envs(1, eval_env=eval_env, no_log=True)) for eval_env in (False, True)]

        print(json.dumps({{
            "hier_td3": manager_envs("hier_td3"),
            "td3": manager_envs("td3"),
            "env_kwargs_kept": manager_envs("td3", env_kwargs={{"evaluate": True}}),
            "eval_env_kwargs_given": manager_envs("td3", eval_env_kwargs={{"evaluate": False}}),
            "enjoy": evaluate(test_env()),
            "enjoy_explicit": evaluate(test_env(env_kwargs={{"evaluate": False}})),
        }}))
        """,
    )
    assert result == {
        "hier_td3": [False, True],
        "td3": [False, True],
        "env_kwargs_kept": [True, True],
        "eval_env_kwargs_given": [False, False],
        "enjoy": True,
        "enjoy_explicit": False,
    }


def test_sampler_samples_constructor_arguments() -> None:
    import inspect

    import optuna
    from sb3_hrl import HierarchicalTD3
    from zoo_plugin.sampler import convert_hier_td3_params, sample_hier_td3_params

    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    sampled = sample_hier_td3_params(trial, n_actions=2, n_envs=1, additional_args={})
    assert set(sampled) <= set(inspect.signature(HierarchicalTD3).parameters)
    assert convert_hier_td3_params(trial.params) == sampled


# One torch thread: on small CPUs the shipped 300x300 networks train about twice as fast.
ZOO_ARGS = ("--algo", "hier_td3", "--env", ENV_ID, "--num-threads", "1")


def test_train_then_enjoy(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    train = run_python(
        tmp_path,
        "-m", "rl_zoo3.train", *ZOO_ARGS,
        "-n", "1500", "--eval-freq", "1000", "--eval-episodes", "1",
        "-f", str(logs), "--seed", "0",
        timeout=900, with_stderr=True,
    )  # fmt: skip
    # The preset's time feature widens a copy of the task's space, so gymnasium's checker has nothing to report.
    assert "not within the observation space" not in train
    run_dir = logs / "hier_td3" / f"{ENV_ID}_1"
    assert (run_dir / f"{ENV_ID}.zip").is_file()
    assert (run_dir / "evaluations.npz").is_file()
    assert "evaluation env uses the fixed evaluation goal" in train
    enjoy = run_python(
        tmp_path,
        "-m", "rl_zoo3.enjoy", *ZOO_ARGS,
        "-f", str(logs), "--no-render", "-n", "600",
        timeout=600,
    )  # fmt: skip
    assert "Episode Reward" in enjoy  # 600 steps cover at least one 500-step episode


def test_an_unlisted_id_reads_the_block_derived_from_the_default_block(tmp_path: Path) -> None:
    """An id that no preset file lists gets the block that ``method_kwargs`` gives it, with ``--hyperparams`` on top."""
    result = run_json(
        tmp_path,
        f"""
        import argparse, json
        from rl_zoo3.exp_manager import ExperimentManager
        from sb3_hrl.presets import block

        def read(env_id, **kwargs):
            config = "{Path(__file__).resolve().parents[1] / "hyperparams" / "aclg.yml"}"
            manager = ExperimentManager(argparse.Namespace(), "hier_td3", env_id, "logs", config=config, **kwargs)
            return manager.read_hyperparameters()[0]

        derived = read("AntMaze_Open_Diverse_GR-v4", hyperparams={{"landmark_coef": 3.0}})
        print(json.dumps({{
            "derived": derived == {{**block("AntMaze_Open_Diverse_GR-v4", "aclg"), "landmark_coef": 3.0}},
            "noise": derived["low_noise_sigma"],
            "listed": read("AntMaze_UMaze-v5") == block("AntMaze_UMaze-v5", "aclg"),
        }}))
        """,
    )
    assert result == {"derived": True, "noise": 0.033, "listed": True}


def test_an_unlisted_stock_env_trains_then_enjoys(tmp_path: Path) -> None:
    """``--env PointMaze_Open-v3`` as written: the block derived from the preset (scale settings from the maze), the
    env's own random goals in evaluation, and ``is_success`` from the maze's ``success`` in the evaluations."""
    logs, stock = tmp_path / "logs", ("--algo", "hier_td3", "--env", "PointMaze_Open-v3", "--num-threads", "1")
    small = ["learning_starts:100", "batch_size:32", "high_batch_size:16", "policy_kwargs:'dict(net_arch=[32])'"]
    train = run_python(
        tmp_path,
        "-m", "rl_zoo3.train", *stock, "-conf", str(Path(__file__).resolve().parents[1] / "hyperparams" / "hiro.yml"),
        "-n", "700", "--eval-freq", "600", "--eval-episodes", "1", "-f", str(logs), "--seed", "0", "-params", *small,
        timeout=900, with_stderr=True,
    )  # fmt: skip
    assert "evaluation env uses the fixed evaluation goal" not in train
    assert "PointMaze_Open-v3 has no block" in train
    run_dir = logs / "hier_td3" / "PointMaze_Open-v3_1"
    evaluations = np.load(run_dir / "evaluations.npz")
    assert evaluations["successes"].shape == (1, 1)  # the zoo found is_success in the episode's last info
    enjoy = run_python(tmp_path, "-m", "rl_zoo3.enjoy", *stock, "-f", str(logs), "--no-render", "-n", "400", timeout=600)
    assert "Episode Reward" in enjoy  # 400 steps cover one 300-step episode


def test_optimize_runs_a_trial(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    run_python(
        tmp_path,
        "-m", "rl_zoo3.train", *ZOO_ARGS,
        "-n", "600", "-optimize", "--n-trials", "1", "--n-evaluations", "1", "--eval-episodes", "1",
        "--no-optim-plots", "-f", str(logs), "--seed", "0",
        timeout=600,
    )  # fmt: skip
    (report,) = (logs / "hier_td3").glob(f"report_{ENV_ID}_*.csv")
    assert "params_subgoal_freq" in report.read_text().splitlines()[0]


RESUME_CONFIG = f"""
{ENV_ID}:
  n_timesteps: 100000
  policy: 'MultiInputPolicy'
  policy_kwargs: "dict(net_arch=[16])"
  learning_starts: 100
  batch_size: 32
  high_batch_size: 16
  subgoal_range: 10.0
  adjacency_coef: 1.0
  adjacency_train_freq: 300
  adjacency_epochs: 1
  landmark_loss: 'aclg'
  n_coverage_landmarks: 4
  n_novelty_landmarks: 4
  landmark_start_step: 300
  landmark_initial_samples: 50
  landmark_refresh_freq: 100
  correction: 'model'
  gradient_penalty_coef: 1.0
  gradient_penalty_probes: 2
  rollout_planning_coef: 0.001
  dynamics_start_step: 300
  dynamics_train_freq: 300
  gcmr_start_step: 300
  dynamics_kwargs: {{hidden_size: 16, max_epochs: 2}}
"""


def _state(path: Path) -> tuple[int, dict, dict]:
    """Step counter, every saved network/optimizer state and the landmark/adjacency memories of a zip."""
    from sb3_hrl import HierarchicalTD3

    model = HierarchicalTD3.load(path, device="cpu")
    memories = {
        "cells": model.adjacency_memory.n_cells,
        "pairs": model.adjacency_memory.n_adjacent_pairs,
        "novelty": model.novelty_queue.observations.clone(),
        "landmarks": model.landmark_graph.landmarks.clone(),
    }
    return model.num_timesteps, model.get_parameters(), memories


def _assert_same(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    elif hasattr(a, "shape"):
        assert a.shape == b.shape and bool((a == b).all())
    else:
        assert a == b


@pytest.mark.slow
def test_sigkill_then_resume_continues_from_the_checkpoint(tmp_path: Path) -> None:
    """Kill a zoo run mid-way; ``-i`` on its last checkpoint continues the counter, weights and buffers."""
    import pickle
    import signal
    import time

    (tmp_path / "resume.yml").write_text(RESUME_CONFIG)
    logs = tmp_path / "logs"
    args = ("-m", "rl_zoo3.train", *ZOO_ARGS, "-conf", "resume.yml", "-f", str(logs), "--seed", "0", "--save-replay-buffer")
    first = logs / "hier_td3" / f"{ENV_ID}_1"
    process = subprocess.Popen([sys.executable, *args, "--save-freq", "400"], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 600
        while not (first / "rl_model_replay_buffer_800_steps.pkl").exists():
            assert process.poll() is None, process.stderr.read().decode()[-3000:]
            assert time.monotonic() < deadline, "no second checkpoint within 10 minutes"
            time.sleep(0.5)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    assert not list(first.glob(f"{ENV_ID}.zip"))  # killed: no end-of-run save
    # the newest checkpoint with its buffers is complete (written through a temporary file, then renamed)
    steps = max(int(p.name.split("_")[-2]) for p in first.glob("rl_model_replay_buffer_*_steps.pkl"))
    checkpoint = first / f"rl_model_{steps}_steps.zip"
    saved_steps, saved_params, saved_memories = _state(checkpoint)
    assert saved_steps == steps
    with open(first / f"rl_model_replay_buffer_{steps}_steps.pkl", "rb") as file:
        saved_buffer = pickle.load(file)

    # resume with nothing left to train: the model and buffers come back exactly as checkpointed
    run_python(tmp_path, *args, "-i", str(checkpoint), "-n", str(steps), timeout=600)
    second = logs / "hier_td3" / f"{ENV_ID}_2"
    resumed_steps, resumed_params, resumed_memories = _state(second / f"{ENV_ID}.zip")
    assert resumed_steps == steps
    _assert_same(resumed_params, saved_params)
    _assert_same(resumed_memories, saved_memories)
    assert "dynamics" in saved_params and "adjacency_network" in saved_params and "rnd" in saved_params
    with open(second / "replay_buffer.pkl", "rb") as file:
        resumed_buffer = pickle.load(file)
    _assert_same(resumed_buffer.low.ring.data, saved_buffer.low.ring.data)
    _assert_same(resumed_buffer.high.ring.data, saved_buffer.high.ring.data)

    # resume with 200 more steps: the counter and the buffers continue
    run_python(tmp_path, *args, "-i", str(checkpoint), "-n", str(steps + 200), "--save-freq", "100", timeout=600)
    third = logs / "hier_td3" / f"{ENV_ID}_3"
    assert _state(third / f"{ENV_ID}.zip")[0] == steps + 200
    assert (third / f"rl_model_{steps + 100}_steps.zip").is_file()  # the resumed run checkpoints too
    with open(third / "replay_buffer.pkl", "rb") as file:
        continued = pickle.load(file)
    # SB3 runs callbacks before it stores the step's transition: a checkpoint at step N holds N - 1 of them
    kept = len(saved_buffer.low)
    assert kept == steps - 1 and len(continued.low) == kept + 200
    for key, rows in saved_buffer.low.ring.data.items():
        assert bool((continued.low.ring.data[key][:kept] == rows[:kept]).all()), key


def test_a_bad_value_in_a_zoo_config_names_the_key(tmp_path: Path) -> None:
    (tmp_path / "bad.yml").write_text(f"{ENV_ID}:\n  policy: 'MultiInputPolicy'\n  n_timesteps: 100\n  correction: 'mopc'\n")
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", *ZOO_ARGS, "-conf", "bad.yml", "-f", str(tmp_path / "logs")],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert result.returncode != 0
    assert result.stderr.strip().splitlines()[-1].startswith("ValueError: Unknown correction='mopc': use one of")


@pytest.mark.slow
# The *_bf16 presets differ from their base only in the precision arguments (tests/test_precision.py and the
# bf16 tests of test_gcmr.py cover those); on a CPU without native bf16 their zoo run is several times slower.
@pytest.mark.parametrize("preset", ["hiro", "hrac", "higl", "aclg", "gcmr", "aclg_gcmr"])
def test_each_preset_trains_through_the_zoo_with_its_features_on(preset: str, tmp_path: Path) -> None:
    """Every preset of hyperparams/ through ``-conf``, with start steps moved early so that its adjacency network,
    landmark graph, dynamics model and GCMR terms all train within a short run (small networks for speed)."""
    config = Path(__file__).resolve().parents[1] / "hyperparams" / f"{preset}.yml"
    early = [
        "learning_starts:100", "landmark_start_step:300", "adjacency_train_freq:300", "dynamics_start_step:300",
        "gcmr_start_step:300", "dynamics_train_freq:200", "landmark_initial_samples:200", "batch_size:32",
        "high_batch_size:16", "policy_kwargs:'dict(net_arch=[32])'",
    ]  # fmt: skip
    stdout = run_python(
        tmp_path,
        "-m", "rl_zoo3.train", *ZOO_ARGS, "-conf", str(config), "-n", "600", "--eval-freq", "600",
        "--eval-episodes", "1", "--log-interval", "1", "-f", str(tmp_path / "logs"), "--seed", "0", "-params", *early,
        timeout=900,
    )  # fmt: skip
    assert "evaluation env uses the fixed evaluation goal" in stdout
    assert (tmp_path / "logs" / "hier_td3" / f"{ENV_ID}_1" / f"{ENV_ID}.zip").is_file()
    logged = {line.strip("| ").split()[0] for line in stdout.splitlines() if line.startswith("|    ")}
    if preset in ("gcmr", "aclg_gcmr"):
        assert {"osrp_loss", "gradient_penalty", "dynamics_holdout_mse", "relabel_shift"} <= logged
    if preset in ("higl", "aclg", "aclg_gcmr"):
        assert {"landmark_loss", "adjacency_network_loss"} <= logged


@pytest.mark.slow
def test_two_optimize_workers_share_one_journal_storage(tmp_path: Path) -> None:
    """The multi-machine recipe on one machine: two ``--optimize`` workers, one Optuna journal file."""
    journal = tmp_path / "study.log"
    args = [
        sys.executable, "-m", "rl_zoo3.train", *ZOO_ARGS, "-n", "600", "-optimize", "--n-trials", "1",
        "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots", "--storage", str(journal),
        "--study-name", "shared", "-params", "policy_kwargs:'dict(net_arch=[16])'",
    ]  # fmt: skip
    workers = [
        subprocess.Popen([*args, "-f", str(tmp_path / f"logs{i}"), "--seed", str(i)], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    for worker in workers:
        _, stderr = worker.communicate(timeout=900)
        assert worker.returncode == 0, stderr[-3000:]
    import optuna

    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))
    trials = optuna.load_study(study_name="shared", storage=storage).trials
    assert len(trials) == 2 and {t.state for t in trials} == {optuna.trial.TrialState.COMPLETE}
