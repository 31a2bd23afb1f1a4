"""The benchmark commands: the FLOP model against a hand count, the speed report of a tiny run, the learn
command's CSVs, skipping and plot, and a tiny real zoo run (slow)."""

from __future__ import annotations

import json
import re
import shlex
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3, gcmr, precision
from sb3_hrl.benchmark.__main__ import main
from sb3_hrl.benchmark.configs import PresetNotFoundError, find_config
from sb3_hrl.benchmark.flops import hierarchical_step_flops, mlp_flops, td3_step_flops
from sb3_hrl.benchmark import learn, speed
from sb3_hrl.benchmark.learn import CSV_COLUMNS, Schedule, evaluation_rows
from sb3_hrl.benchmark.speed import SECTIONS, SectionTimer, timed

ENV_ID = "PointMazeU-v0"
# A network small enough to count by hand: every hidden layer is 2 wide.
TINY = dict(net_arch=[2], n_critics=2, batch_size=1, high_batch_size=1, high_train_freq=1, subgoal_freq=1)


def test_mlp_flops() -> None:
    assert mlp_flops([3, 2, 1]) == 2 * (3 * 2 + 2 * 1)


def test_td3_flops_match_a_hand_count() -> None:
    # actor [3, 2, 1]: 2 * (6 + 2) = 16; critic [4, 2, 1]: 2 * (8 + 2) = 20.
    # Update: target 16 + 2 * 20, critics 2 * 3 * 20, half an actor update (3 * 16 + 2 * 20) / 2.
    flops = td3_step_flops(3, 1, [2], n_critics=2, batch_size=1, policy_delay=2)
    assert flops == {"act": 16, "update": 56 + 120 + 44}


def test_hiro_flops_match_a_hand_count() -> None:
    # obs 1, goal 1, action 1. Low actor [2, 2, 1] = 12, low critic [3, 2, 1] = 16,
    # high actor [3, 2, 1] = 16, high critic [4, 2, 1] = 20.
    flops = hierarchical_step_flops(1, 1, 1, n_correction_candidates=1, **TINY)
    assert flops == {
        "act": 12 + 16,  # low actor every step, high actor every c = 1 steps
        "low_critic": (12 + 2 * 16) + 2 * 3 * 16,  # target actor and critics, both critics trained
        "low_actor": 3 * 12 + 2 * 16,  # actor trained through Q1 (input gradient only)
        "high_update": (16 + 2 * 20) + 2 * 3 * 20 + (3 * 16 + 2 * 20),
        "correction": 3 * 1 * 12,  # original, achieved and 1 Gaussian candidate, c = 1 step of the low actor
    }


def test_gcmr_flops_match_a_hand_count() -> None:
    # Dynamics over state [obs, ag] = 2 with 1 action: [3, 2, 2, 4] = 2 * (6 + 4 + 8) = 36 per sample.
    flops = hierarchical_step_flops(
        1, 1, 1,
        n_correction_candidates=1, correction="model",
        gradient_penalty_coef=1.0, critic_updates_per_step=2, gradient_penalty_freq=2, gradient_penalty_probes=3,
        rollout_planning_coef=1.0, rollout_planning_freq=1, planning_goals_per_state=1, planning_subgoals_per_goal=2,
        dynamics_kwargs={"n_members": 1, "hidden_size": 2, "max_epochs": 1}, dynamics_train_freq=4, dynamics_rows=10,
        **TINY,
    )  # fmt: skip
    assert flops["low_critic"] == 2 * ((12 + 2 * 16) + 2 * 3 * 16)  # 2 critic updates per env step
    # One penalty per 2 critic updates on 1 x 3 probes: double backprop 6F per critic, dynamics F + F.
    assert flops["gradient_penalty"] == 3 * (2 * 6 * 16 + 2 * 36)
    # 1 (state, goal) pair: pi_hi once; 2 rows: low actor trained, dynamics and pi_hi(s') pass the gradient,
    # 2 evaluations of both high critics pass it.
    assert flops["rollout_planning"] == 16 + 2 * (3 * 12 + 2 * 36 + 2 * 16 + 2 * 2 * 2 * 20)
    assert flops["correction"] == 3 * 1 * (12 + 36)  # the low actor and the dynamics at each rollout step
    # 10 rows, 20 % held out, 1 epoch, 1 member, forward and backward, every 4 steps.
    assert flops["dynamics_training"] == pytest.approx(8 * 3 * 36 / 4)


def test_landmark_flops_match_a_hand_count() -> None:
    flops = hierarchical_step_flops(
        1, 1, 1, landmark_loss="aclg", n_coverage_landmarks=1, n_novelty_landmarks=1, landmark_refresh_freq=2,
        landmark_initial_samples=5, rnd_batch_size=1, **TINY,
    )  # fmt: skip
    value = 12 + 2 * 16  # low actor and both critics
    # k = 1 sample: V(cur -> goal), V(landmarks -> goal), V(cur -> landmarks); best path over 2 x 2 x 1.
    assert flops["landmark_selection"] == 1 * (2 * 2 + 1) * value + 2 * 2**2 * 1
    # All 2 x 2 landmark pairs, Floyd-Warshall 2 * 2^3, farthest points 1 x 5 x 3 * goal_dim; every 2 steps.
    assert flops["landmark_refresh"] == (4 * value + 2 * 8 + 1 * 5 * 3) / 2
    rnd = mlp_flops([1, 128, 128, 128])
    assert flops["rnd"] == 4 * rnd + 2 * rnd


def test_section_timer_is_exclusive() -> None:
    timer = SectionTimer(th.device("cpu"))

    class Work:
        def outer(self) -> None:
            self.inner()

        def inner(self) -> None:
            pass

    work = Work()
    assert timed(timer, work, "outer", "a") and timed(timer, work, "inner", "b")
    assert not timed(timer, work, "missing", "c")
    work.outer()
    assert timer.calls == {"a": 1, "b": 1}
    assert timer.seconds["a"] >= 0 and timer.seconds["b"] >= 0


def test_missing_preset_is_named(tmp_path: Path) -> None:
    with pytest.raises(PresetNotFoundError, match="gcmr.yml"):
        find_config("gcmr", tmp_path)


@pytest.mark.parametrize("command", ["explore", "planner", "refit"])
def test_a_missing_checkpoint_file_is_a_usage_error_that_names_it(command: str, tmp_path: Path, capsys) -> None:
    (tmp_path / "model.zip").write_bytes(b"")
    (tmp_path / "buffer.pkl").write_bytes(b"")
    env = [] if command == "refit" else ["--env", "PointMazeU-v0"]
    out = ["--out", str(tmp_path / "out")] if command == "refit" else []
    # SB3's loaders also accept a name without its suffix, so "model" and "buffer" are found.
    for flag, model, buffer in (("--model", "lost.zip", "buffer"), ("--replay-buffer", "model", "lost.pkl")):
        argv = [command, *env, "--model", str(tmp_path / model), "--replay-buffer", str(tmp_path / buffer), *out]
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        lost = model if flag == "--model" else buffer
        assert f"argument {flag}: no such file: {tmp_path / lost}" in capsys.readouterr().err


def test_speed_report(tmp_path: Path, capsys) -> None:
    report_path = tmp_path / "speed.json"
    args = ["speed", "--env", ENV_ID, "--configs", "hiro", "--steps", "60", "--warmup-steps", "40", "--repeats", "1"]
    assert main([*args, "--threads", "1", "--count-launches", "--json", str(report_path)]) == 0
    report = json.loads(report_path.read_text())
    assert report["skipped"] == {}
    assert {run["config"] for run in report["runs"]} == {"td3", "hiro"}  # td3 is always the baseline
    configs = report["summary"]["configs"]
    assert configs["td3"]["step_time_vs_td3"] == 1.0
    for name, summary in configs.items():
        assert summary["steps_per_s"] > 0
        assert set(summary["ms_per_step"]) == set(SECTIONS)
        # The exclusive sections add up to the measured step time.
        assert sum(summary["ms_per_step"].values()) == pytest.approx(summary["step_ms"], rel=1e-6)
        assert summary["ms_per_step"]["env"] > 0 and summary["ms_per_step"]["low_update"] > 0
        assert summary["floor"]["floor_ms"] > 0 and summary["floor"]["measured_over_floor"] > 1
        # Peaks: the imports can set both in a run this short, so the run's peak is only never below.
        assert summary["peak_rss_mb"] >= summary["rss_before_model_mb"] > 0
        assert summary["features_at_start"] == [{"learning": True}]
    assert configs["hiro"]["ms_per_step"]["high_update"] > 0 and configs["hiro"]["ms_per_step"]["correction"] > 0
    assert configs["td3"]["ms_per_step"]["high_update"] == 0
    assert report["summary"]["matmul_flops_per_s"] > 1e8
    # --count-launches: launches and host syncs per env step, charged to the same sections as the time.
    hiro, td3 = configs["hiro"]["dispatch"], configs["td3"]["dispatch"]
    assert hiro["steps"] == 60 and hiro["launches_per_step"]["correction"] > 0
    assert "correction" not in td3["launches_per_step"]
    assert td3["syncs_per_step"]["low_update"] >= 1  # SB3's TD3 reads its losses to the host at each update
    assert hiro["launch_floor_ms"] == pytest.approx(1000 * hiro["launches_per_step_total"] * hiro["op_overhead_s"])
    assert configs["hiro"]["calls"]["env"] == 2 * 60  # step_async + step_wait of the timed steps, not the counted ones
    table = capsys.readouterr().out
    assert "launch" in table.splitlines()[0] and "host cost of one launch" in table


def test_speed_with_subprocess_envs(tmp_path: Path, capsys) -> None:
    """Two SubprocVecEnv envs in the benchmark's own (spawned, non-daemonic) process, with one override reaching
    both configurations and one only the configuration that takes it (where it changes nothing: HIRO plans
    with no landmarks)."""
    report_path = tmp_path / "speed.json"
    args = ["speed", "--env", ENV_ID, "--configs", "hiro", "--steps", "40", "--warmup-steps", "40", "--repeats", "1"]
    args += ["--n-envs", "2", "--vec-env", "subproc", "--set", "gradient_steps=-1", "--threads", "1"]
    args += ["--set", "gcmr_precision=float32"]  # "auto" is bf16 on a CPU with native bf16
    assert main([*args, "--set", "landmark_precision=bfloat16", "--json", str(report_path)]) == 0
    report = json.loads(report_path.read_text())
    assert report["skipped"] == {}
    assert {(run["config"], run["n_envs"], run["vec_env"], run["gradient_steps"]) for run in report["runs"]} == {
        ("td3", 2, "subproc", -1),
        ("hiro", 2, "subproc", -1),
    }
    assert all(config["reduced_precision"] == [] for config in report["summary"]["configs"].values())
    assert "below float32" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("kwargs", "reduced"),
    [
        (dict(), []),
        (dict(landmark_precision="bfloat16"), []),  # HIRO plans with no landmarks
        (dict(correction="none", gcmr_precision="bfloat16"), []),
        (dict(gcmr_precision="bfloat16"), ["gcmr_precision"]),  # HIRO's correction
        (dict(correction="model", gcmr_precision="bfloat16"), ["gcmr_precision"]),
        (dict(landmark_loss="aclg", landmark_precision="bfloat16", gcmr_precision="bfloat16"), ["gcmr_precision", "landmark_precision"]),
    ],
)
def test_reduced_precision_names_only_the_settings_that_change_a_computation(kwargs: dict, reduced: list) -> None:
    settings = {"gcmr_precision": "float32", "landmark_precision": "float32", **kwargs}  # not "auto": machine-bound
    assert speed.reduced_precision(HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **settings)) == reduced


@pytest.mark.parametrize("native", [True, False])
def test_reduced_precision_follows_what_auto_resolves_to(native: bool, monkeypatch) -> None:
    monkeypatch.setattr(precision, "native_bf16", lambda device: native)
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv())  # gcmr_precision="auto": HIRO's correction
    assert speed.reduced_precision(model) == (["gcmr_precision"] if native else [])


def test_speed_rejects_an_unknown_override() -> None:
    with pytest.raises(SystemExit, match="gradient_stepz"):
        main(["speed", "--configs", "hiro", "--set", "gradient_stepz=2"])


@pytest.mark.parametrize("algo", ["td3", "hier"])
def test_floor_per_env_step_follows_n_envs_and_gradient_steps(algo: str) -> None:
    """SB3 trains once per train_freq steps of every env: 2 envs with gradient_steps=-1 do the updates of one env
    with gradient_steps=1 per env step, and 2 envs with gradient_steps=1 half of them."""
    from stable_baselines3 import TD3
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_hrl import HierarchicalTD3
    from sb3_hrl.benchmark.speed import model_flops

    def low_update_flops(n_envs: int, gradient_steps: int) -> float:
        env = make_vec_env(ENV_ID, n_envs=n_envs)
        algo_class = TD3 if algo == "td3" else HierarchicalTD3
        model = algo_class("MultiInputPolicy", env, gradient_steps=gradient_steps, policy_kwargs={"net_arch": [8]})
        flops = model_flops(model)
        return sum(flops.get(key, 0.0) for key in ("update", "low_critic", "low_actor"))

    one = low_update_flops(1, 1)
    assert one > 0
    assert low_update_flops(2, -1) == pytest.approx(one)
    assert low_update_flops(2, 1) == pytest.approx(one / 2)


def write_run(out: Path, config: str, seed: int, steps: list[int], success: list[float], eval_freq: int = 1000) -> None:
    """A finished run's CSV and metadata, as the learn command writes them."""
    name = f"{ENV_ID}_{config}_seed{seed}"
    rows = [",".join(CSV_COLUMNS)] + [f"{s},{p},-100,0,{s / 10}" for s, p in zip(steps, success)]
    (out / f"{name}.csv").write_text("\n".join(rows) + "\n")
    (out / f"{name}.json").write_text(json.dumps({"eval_freq": eval_freq, "eval_episodes": 1}))


def test_learn_skips_finished_runs_and_plots_every_finished_run_of_the_folder(tmp_path: Path, capsys) -> None:
    for seed, success in enumerate(([0.0, 0.5], [0.0, 1.0])):
        write_run(tmp_path, "hiro", seed, [1000, 2000], success)
    write_run(tmp_path, "td3_her", 0, [1000, 2000], [0.0, 0.0])  # from an earlier call
    write_run(tmp_path, "aclg", 0, [1000], [0.0])  # finished for an earlier, shorter --steps: drawn to its length
    write_run(tmp_path, "hrac", 0, [500, 1000, 1500, 2000], [0.0] * 4, eval_freq=500)  # another protocol: left out
    (tmp_path / f"{ENV_ID}_my_preset_seed0.csv").write_text("")  # no such preset: left out
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "2", "--steps", "2000", "--eval-freq", "1000"]
    assert main([*args, "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    assert not (tmp_path / "zoo_logs").exists()  # nothing was trained
    png = tmp_path / f"{ENV_ID}_success_rate.png"
    assert png.stat().st_size > 0
    assert f"plot: {png} (hiro, aclg, td3_her)" in capsys.readouterr().out


def test_learn_plots_a_longer_earlier_run_to_its_own_end(tmp_path: Path, monkeypatch) -> None:
    for seed in range(2):
        write_run(tmp_path, "hiro", seed, [1000, 2000], [0.0, 0.5])
    write_run(tmp_path, "aclg", 0, [1000, 2000, 3000, 4000], [0.0, 0.0, 0.5, 1.0])  # an earlier call's --steps 4000
    drawn: dict[str, list[int]] = {}
    figure = learn.curves_figure

    def record(env_id: str, curves: dict[str, list[learn.Curve]], schedule: Schedule) -> object:
        drawn.update({curve.config: curve.steps.tolist() for runs in curves.values() for curve in runs})
        return figure(env_id, curves, schedule)

    monkeypatch.setattr(learn, "curves_figure", record)
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "2", "--steps", "2000", "--eval-freq", "1000"]
    assert main([*args, "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    assert drawn == {"hiro": [1000, 2000], "aclg": [1000, 2000, 3000, 4000]}


def test_the_mean_over_seeds_goes_on_with_the_seeds_that_ran_further() -> None:
    short = (np.array([1000, 2000]), np.array([0.0, 0.5]))
    long = (np.array([1000, 2000, 3000]), np.array([0.0, 1.0, 0.6]))
    steps, mean, std, n_seeds = learn.mean_over_seeds([short, long])
    assert steps.tolist() == [1000, 2000, 3000] and n_seeds.tolist() == [2, 2, 1]
    assert mean.tolist() == [0.0, 0.75, 0.6] and std.tolist() == [0.0, 0.25, 0.0]


def test_learn_first_seed_adds_seeds_without_the_first_ones(tmp_path: Path, capsys) -> None:
    """Seed 1 is complete and seed 0 never ran: ``--first-seed 1`` plans seed 1 only, so nothing trains."""
    write_run(tmp_path, "hiro", 1, [1000, 2000], [0.0, 1.0])
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "1", "--steps", "2000", "--eval-freq", "1000"]
    args += ["--eval-episodes", "1", "--out", str(tmp_path)]
    assert main([*args, "--first-seed", "1"]) == 0
    assert not (tmp_path / "zoo_logs").exists()
    assert f"{ENV_ID}_hiro_seed1: complete, skipped" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--first-seed must be >= 0"):
        main([*args, "--first-seed", "-1"])


def test_evaluation_rows_from_zoo_logs(tmp_path: Path) -> None:
    np.savez(
        tmp_path / "evaluations.npz",
        timesteps=np.array([500, 1000]),
        results=np.array([[-500.0, -300.0], [-100.0, -100.0]]),
        ep_lengths=np.array([[500, 500], [500, 500]]),
        successes=np.array([[0.0, 1.0], [1.0, 1.0]]),
    )
    monitor = '#{"t_start": 0, "env_id": "PointMazeU-v0"}\nr,l,t\n-500,500,4.5\n-500,500,9.0\n'
    (tmp_path / "0.monitor.csv").write_text(monitor)
    assert evaluation_rows(tmp_path) == [
        {"steps": 500, "success_rate": 0.5, "mean_reward": -400.0, "std_reward": 100.0, "wall_time_s": 4.5},
        {"steps": 1000, "success_rate": 1.0, "mean_reward": -100.0, "std_reward": 0.0, "wall_time_s": 9.0},
    ]


@pytest.mark.slow
def test_learn_trains_then_skips(tmp_path: Path) -> None:
    """A real zoo run (the installed package, as the zoo's subprocess sees it): CSV, PNG, then a skip."""
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "1", "--steps", "1000", "--eval-freq", "500"]
    args += ["--eval-episodes", "1", "--out", str(tmp_path), "--jobs", "1"]
    assert main(args) == 0
    csv_path = tmp_path / f"{ENV_ID}_hiro_seed0.csv"
    lines = csv_path.read_text().splitlines()
    assert lines[0] == ",".join(CSV_COLUMNS) and [line.split(",")[0] for line in lines[1:]] == ["500", "1000"]
    meta_text = (tmp_path / f"{ENV_ID}_hiro_seed0.json").read_text()
    meta = json.loads(meta_text)
    assert meta["zoo_command"].startswith("python -m rl_zoo3.train --algo hier_td3")
    assert "-conf hyperparams/hiro.yml" in meta["zoo_command"] and "-f zoo_logs/PointMazeU-v0_hiro_seed0" in meta["zoo_command"]
    assert str(tmp_path) not in meta_text and sys.executable not in meta_text  # readable on another machine
    assert meta["precisions"] == {"gcmr_precision": "float32", "landmark_precision": "float32"} or meta["bf16"]["native_bf16"]
    assert (tmp_path / f"{ENV_ID}_success_rate.png").is_file()
    mtime = csv_path.stat().st_mtime_ns
    assert main(args) == 0
    assert csv_path.stat().st_mtime_ns == mtime


# Resuming an interrupted hier_td3 run: fake zoo folders (what the zoo writes: evaluations.npz, 0.monitor.csv and
# the --save-freq checkpoints) drive the learn command's decisions and its CSV; a real kill is the slow test below.


def zoo_run(run, schedule: Schedule, segments: list[dict]) -> None:
    """A run's ``segments.json`` as ``train`` writes it, for the given segments."""
    run.log_dir.mkdir(parents=True, exist_ok=True)
    record = {"protocol": learn.protocol(run, schedule), "segments": segments}
    run.record_path.write_text(json.dumps(record))


def segment(number: int, start: int = 0, resumed_from: str | None = None) -> dict:
    return {"folder": f"{ENV_ID}_{number}", "resumed_from": resumed_from, "start_step": start,
            "zoo_command": f"fake zoo command {number}", "started": "2024-01-01T00:00:00+00:00"}  # fmt: skip


def zoo_folder(
    folder: Path,
    evaluations: dict[int, float],
    episode_ends: list[int],
    clock: list[float],
    checkpoints: dict[int, bool],
) -> None:
    """A zoo folder: evaluations (step -> success), training episodes (end steps counted from the folder's start,
    monitor clock) and checkpoints (step -> whether its buffers were written)."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = sorted(evaluations)
    np.savez(
        folder / "evaluations.npz",
        timesteps=np.array(steps),
        results=np.array([[-100.0] for _ in steps]),
        ep_lengths=np.array([[500] for _ in steps]),
        successes=np.array([[evaluations[step]] for step in steps]),
    )
    lengths = np.diff([0, *episode_ends])
    rows = "".join(f"-500,{length},{t}\n" for length, t in zip(lengths, clock))
    header = f'#{{"t_start": 0, "env_id": "{ENV_ID}"}}\nr,l,t\n'
    (folder / "0.monitor.csv").write_text(f"{header}{rows}-5,1")  # the last row cut short by a kill
    for step, with_buffer in checkpoints.items():
        (folder / f"rl_model_{step}_steps.zip").write_bytes(b"model")
        if with_buffer:
            (folder / f"rl_model_replay_buffer_{step}_steps.pkl").write_bytes(b"buffers")


@pytest.fixture
def hiro_run(tmp_path: Path):
    return learn.Run(find_config("hiro"), ENV_ID, 0, tmp_path)


def test_plan_picks_the_newest_checkpoint_with_buffers_and_evaluation(hiro_run, tmp_path: Path) -> None:
    schedule = Schedule(5000, 1000, 1)
    assert learn.plan(hiro_run, schedule) == (None, None)  # no logs: a fresh start, nothing to say
    first = hiro_run.zoo_folder(f"{ENV_ID}_1")
    # killed while evaluating at 3000 (checkpointed, not yet evaluated); 4000's buffers are missing
    zoo_folder(first, {1000: 0, 2000: 0}, [500, 1000, 1500, 2000], [1, 2, 3, 4], {1000: True, 2000: True, 3000: True})
    zoo_run(hiro_run, schedule, [segment(1)])
    checkpoint, reason = learn.plan(hiro_run, schedule)
    assert checkpoint == learn.Checkpoint(first, 2000) and "resuming from step 2000" in reason
    # the command resumes with -i and keeps checkpointing
    command = learn.zoo_command(hiro_run, schedule, 1, "cpu", checkpoint.model)
    assert command[-2:] == ["-i", str(checkpoint.model.resolve())]
    assert command[command.index("--save-freq") + 1] == "1000" and "--save-replay-buffer" in command
    # logs of another evaluation protocol are not resumed
    assert learn.plan(hiro_run, Schedule(5000, 500, 1))[0] is None
    assert "another evaluation protocol" in learn.plan(hiro_run, Schedule(5000, 1000, 2))[1]
    # nor a run whose folders carry no record (older logs)
    hiro_run.record_path.unlink()
    assert learn.plan(hiro_run, schedule)[0] is None


def test_td3_her_restarts(tmp_path: Path) -> None:
    run = learn.Run(find_config("td3_her"), ENV_ID, 0, tmp_path)
    schedule = Schedule(2000, 1000, 1)
    assert "--save-freq" not in learn.zoo_command(run, schedule, 1, "cpu")
    zoo_folder(run.zoo_folder(f"{ENV_ID}_1"), {1000: 0}, [500, 1000], [1, 2], {1000: True})
    zoo_run(run, schedule, [segment(1)])
    checkpoint, reason = learn.plan(run, schedule)
    assert checkpoint is None and "restarting from scratch" in reason and "step counter" in reason


def test_learn_resumes_an_interrupted_run(hiro_run, tmp_path: Path, monkeypatch, capsys) -> None:
    """The first zoo folder was killed at step 3500: checkpoint 3000 lost its buffers (say, a full disk), so the run
    resumes from 2000; its CSV takes 1000 and 2000 from the first folder, 3000 and 4000 from the resumed one."""
    schedule = Schedule(4000, 1000, 1)
    first = hiro_run.zoo_folder(f"{ENV_ID}_1")
    zoo_folder(
        first, {1000: 0.0, 2000: 0.0, 3000: 0.0}, [500, 1000, 1500, 2000, 2500, 3000], [1, 2, 3, 4, 5, 6],
        {1000: True, 2000: True, 3000: False},
    )  # fmt: skip
    (first / ".rl_model_replay_buffer_3000_steps.pkl.partial").write_bytes(b"half")  # the write the kill cut short
    zoo_run(hiro_run, schedule, [segment(1)])
    commands = []

    def fake_zoo(run, record, command, log, threads):
        """The resumed zoo run: evaluations from 3000 on, its monitor clock restarting at 0, new checkpoints."""
        commands.append(command)
        assert not list(first.glob(".*.partial"))  # removed before the zoo starts
        assert record["segments"][-1] == {**record["segments"][-1], "folder": f"{ENV_ID}_2", "start_step": 2000}
        zoo_folder(
            run.zoo_folder(f"{ENV_ID}_2"), {3000: 1.0, 4000: 1.0}, [500, 1000, 1500, 2000], [1.5, 2.5, 3.5, 4.5],
            {3000: True, 4000: True},
        )  # fmt: skip
        return 0

    monkeypatch.setattr(learn, "_run_zoo", fake_zoo)
    monkeypatch.setenv("SB3_HRL_FLUSH_DENORMAL", "1")  # the resumed segment runs with it, the first did not
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "1", "--steps", "4000", "--eval-freq", "1000"]
    args += ["--eval-episodes", "1", "--out", str(tmp_path)]
    assert main(args) == 0
    assert "incomplete: resuming from step 2000" in capsys.readouterr().out
    (command,) = commands
    assert command[command.index("-i") + 1] == str((first / "rl_model_2000_steps.zip").resolve())
    data = learn.read_csv(hiro_run.csv_path)
    assert data["steps"].tolist() == [1000, 2000, 3000, 4000]
    assert data["success_rate"].tolist() == [0, 0, 1, 1]  # 3000 comes from the resumed folder
    # wall time: the first folder's clock up to the checkpoint (4 s at 2000), then 4 s + the resumed clock
    assert data["wall_time_s"].tolist() == [2, 4, 4 + 2.5, 4 + 4.5]
    meta = json.loads(hiro_run.meta_path.read_text())
    assert meta["zoo_command"] == "fake zoo command 1"
    checkpoint = f"hier_td3/{ENV_ID}_1/rl_model_2000_steps.zip"
    assert [(resumed["step"], resumed["checkpoint"]) for resumed in meta["resumed"]] == [(2000, checkpoint)]
    assert "-i" in shlex.split(meta["resumed"][0]["zoo_command"])
    assert meta["flush_denormal"] is False and meta["resumed"][0]["flush_denormal"] is True
    # only the newest checkpoint is kept
    left = sorted(p.relative_to(hiro_run.log_dir).as_posix() for p in hiro_run.log_dir.rglob("rl_model_*"))
    newest = f"hier_td3/{ENV_ID}_2/rl_model_"
    assert left == [f"{newest}4000_steps.zip", f"{newest}replay_buffer_4000_steps.pkl"]
    assert main(args) == 0 and len(commands) == 1  # complete now: skipped


def test_learn_writes_the_csv_of_a_run_whose_zoo_logs_are_complete(hiro_run, tmp_path: Path, monkeypatch) -> None:
    """Killed after the zoo's last evaluation but before the CSV: the CSV comes from the logs, nothing is trained."""
    schedule = Schedule(2000, 1000, 1)
    zoo_folder(hiro_run.zoo_folder(f"{ENV_ID}_1"), {1000: 0.0, 2000: 1.0}, [500, 1000, 1500, 2000], [1, 2, 3, 4],
               {1000: True, 2000: True})  # fmt: skip
    zoo_run(hiro_run, schedule, [segment(1)])
    monkeypatch.setattr(learn, "_run_zoo", lambda *args: pytest.fail("trained again"))
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "1", "--steps", "2000", "--eval-freq", "1000"]
    assert main([*args, "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    assert learn.read_csv(hiro_run.csv_path)["steps"].tolist() == [1000, 2000]
    assert json.loads(hiro_run.meta_path.read_text())["resumed"] == []


def test_learn_writes_the_dynamics_models_health_beside_the_csv(tmp_path: Path, monkeypatch) -> None:
    """The final model's dynamics_history becomes <run>_dynamics.csv, cut at --steps; a model without one writes none."""
    run = learn.Run(find_config("aclg_gcmr"), ENV_ID, 0, tmp_path)
    schedule = Schedule(2000, 1000, 1)
    folder = run.zoo_folder(f"{ENV_ID}_1")
    zoo_folder(folder, {1000: 0.0, 2000: 1.0}, [500, 1000, 1500, 2000], [1, 2, 3, 4], {2000: True})
    history = [dict.fromkeys(gcmr.HEALTH_COLUMNS, 0.5) | {"step": step} for step in (1000, 2000, 3000)]
    with zipfile.ZipFile(folder / f"{ENV_ID}.zip", "w") as archive:
        archive.writestr("data", json.dumps({"dynamics_history": history}))
    zoo_run(run, schedule, [segment(1)])
    monkeypatch.setattr(learn, "_run_zoo", lambda *args: pytest.fail("trained again"))
    args = ["learn", "--env", ENV_ID, "--configs", "aclg_gcmr", "--seeds", "1", "--steps", "2000", "--eval-freq", "1000"]
    assert main([*args, "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    header, *rows = run.dynamics_csv_path.read_text().splitlines()
    assert header.split(",") == list(gcmr.HEALTH_COLUMNS) and [row.split(",")[0] for row in rows] == ["1000", "2000"]
    assert learn.configs_with_results(ENV_ID, tmp_path, None) == [run.config]  # the health CSV is not a run


def test_snapshot_writes_a_run_in_progress_up_to_its_newest_checkpoint(tmp_path: Path, monkeypatch, capsys) -> None:
    """A run resumed once and training on: the snapshot holds the evaluations to its newest usable checkpoint (3000;
    4000 has no buffers yet), the health rows to there, a JSON that says it is a snapshot, and a plot; the logs keep
    every file."""
    run = learn.Run(find_config("aclg_gcmr"), ENV_ID, 1, tmp_path / "results")
    schedule = Schedule(6000, 1000, 1)
    first, second = run.zoo_folder(f"{ENV_ID}_1"), run.zoo_folder(f"{ENV_ID}_2")
    zoo_folder(first, {1000: 0.0, 2000: 0.0, 3000: 0.0}, [500, 1000, 1500, 2000, 2500], [1, 2, 3, 4, 5],
               {1000: True, 2000: True})  # fmt: skip
    zoo_folder(second, {3000: 0.5, 4000: 1.0}, [500, 1000, 1500, 2000], [1, 2, 3, 4], {3000: True, 4000: False})
    history = [dict.fromkeys(gcmr.HEALTH_COLUMNS, 0.5) | {"step": step} for step in (2000, 3000, 4000)]
    with zipfile.ZipFile(second / "rl_model_4000_steps.zip", "w") as archive:  # newest zip: health to 4000
        archive.writestr("data", json.dumps({"dynamics_history": history}))
    resumed = segment(2, start=2000, resumed_from=f"hier_td3/{ENV_ID}_1/rl_model_2000_steps.zip")
    zoo_run(run, schedule, [segment(1), {**resumed, "zoo_command": "python -m rl_zoo3.train -n 6000 -i x.zip"}])
    before = sorted(path.name for path in run.log_dir.rglob("*"))
    monkeypatch.setattr(learn, "_run_zoo", lambda *args: pytest.fail("trained"))
    into = tmp_path / "committed"
    args = ["learn", "--env", ENV_ID, "--configs", "aclg_gcmr", "--seeds", "1", "--first-seed", "1", "--steps", "6000"]
    args += ["--eval-freq", "1000", "--eval-episodes", "1", "--out", str(run.out)]
    assert main([*args, "--snapshot", str(into)]) == 0
    written = learn.Run(run.config, ENV_ID, 1, into)
    data = learn.read_csv(written.csv_path)
    assert data["steps"].tolist() == [1000, 2000, 3000] and data["success_rate"].tolist() == [0, 0, 0.5]
    assert data["wall_time_s"].tolist() == [2, 4, 4 + 2]  # the resumed folder's clock on top of the first's
    meta = json.loads(written.meta_path.read_text())
    assert meta["steps"] == 3000 and [resume["step"] for resume in meta["resumed"]] == [2000]
    assert meta["snapshot"].startswith("the CSVs stop at the 3k checkpoint of a run that goes on to 6k")
    assert "--snapshot" not in meta["benchmark_command"] and "--steps 6000" in meta["benchmark_command"]
    assert [row.split(",")[0] for row in written.dynamics_csv_path.read_text().splitlines()[1:]] == ["2000", "3000"]
    assert (into / f"{ENV_ID}_success_rate.png").is_file() and "plot:" in capsys.readouterr().out
    assert sorted(path.name for path in run.log_dir.rglob("*")) == before  # nothing pruned, nothing written
    assert not run.csv_path.exists()
    # a run with no logs, or a plain zoo TD3 run, is named with what to check, and the call fails
    assert main([*args[:8], "2", *args[9:], "--snapshot", str(into)]) == 1
    assert f"{ENV_ID}_aclg_gcmr_seed2: no segments.json" in capsys.readouterr().err
    assert main(["learn", "--env", ENV_ID, "--configs", "td3_her", "--seeds", "1", "--out", str(run.out),
                 "--snapshot", str(into)]) == 1  # fmt: skip
    assert "keep no checkpoint to snapshot" in capsys.readouterr().err
    # once its newest checkpoint is at the run's own -n, the run is done: its snapshot is its results
    record = json.loads((run.log_dir / learn.RECORD_NAME).read_text())
    record["segments"][-1]["zoo_command"] = "python -m rl_zoo3.train -n 3000 -i x.zip"
    (run.log_dir / learn.RECORD_NAME).write_text(json.dumps(record))
    assert main([*args, "--snapshot", str(into)]) == 0
    assert "snapshot" not in json.loads(written.meta_path.read_text())
    assert "replaces" not in json.loads(written.meta_path.read_text())  # the same run, brought up to date


def test_snapshot_of_another_run_overwrites_committed_results_only_with_a_reason(tmp_path: Path, capsys) -> None:
    """A run restarted from scratch (new start time) must not silently overwrite the results in DIR of the run it
    replaces: without --replace the call fails and DIR is unchanged; with it the new JSON keeps the earlier run's
    summary and the reason, after the earlier run's own 'replaces', and later snapshots of the new run keep it."""
    run = learn.Run(find_config("aclg_gcmr"), ENV_ID, 1, tmp_path / "results")
    schedule = Schedule(6000, 1000, 1)
    zoo_folder(run.zoo_folder(f"{ENV_ID}_1"), {1000: 0.0, 2000: 0.5}, [500, 1000, 1500], [1, 2, 3],
               {1000: True, 2000: True})  # fmt: skip
    zoo_run(run, schedule, [{**segment(1), "started": "2026-12-21T10:00:00+00:00"}])
    into = tmp_path / "committed"
    args = ["learn", "--env", ENV_ID, "--configs", "aclg_gcmr", "--seeds", "1", "--first-seed", "1", "--steps", "6000"]
    args += ["--eval-freq", "1000", "--eval-episodes", "1", "--out", str(run.out), "--snapshot", str(into)]
    written = learn.Run(run.config, ENV_ID, 1, into)
    into.mkdir()
    earlier = {"started": "2026-12-01T10:00:00+00:00", "steps": 130000, "eval_freq": 1000, "eval_episodes": 1,
               "replaces": "a run lost at 90k"}  # fmt: skip
    written.meta_path.write_text(json.dumps(earlier))
    written.csv_path.write_text(f"{','.join(learn.CSV_COLUMNS)}\n5000,0,-500,0,1\n10000,0.3,-400,1,2\n")
    committed = written.csv_path.read_text()
    assert main(args) == 1
    assert "holds another run of the same command and seed (started 2026-12-01" in capsys.readouterr().err
    assert written.csv_path.read_text() == committed and json.loads(written.meta_path.read_text()) == earlier
    assert main([*args, "--replace", "its logs were lost at 130k"]) == 0
    replaces = ["a run lost at 90k", "an earlier run of the same command and seed (started 2026-12-01, to 130k, "
                "first success 10k): its logs were lost at 130k"]  # fmt: skip
    assert json.loads(written.meta_path.read_text())["replaces"] == replaces
    assert learn.read_csv(written.csv_path)["steps"].tolist() == [1000, 2000]
    assert main(args) == 0 and json.loads(written.meta_path.read_text())["replaces"] == replaces
    with pytest.raises(SystemExit, match="--replace only applies to --snapshot"):
        main([*args[:-2], "--replace", "x"])


TINY_HIRO = f"""
{ENV_ID}:
  n_timesteps: 100000
  policy: 'MultiInputPolicy'
  policy_kwargs: "dict(net_arch=[16])"
  buffer_size: 5000
  high_buffer_size: 1000
  learning_starts: 100
  batch_size: 32
  high_batch_size: 16
  subgoal_range: 10.0
"""


@pytest.mark.slow
def test_learn_resumes_a_killed_zoo_run(tmp_path: Path, capsys) -> None:
    """A real learn call (the installed package) killed with its zoo run after the first checkpoint and its
    evaluation; the next call resumes it with -i and writes one CSV over both zoo folders."""
    import os
    import signal
    import subprocess
    import sys
    import time

    presets = tmp_path / "presets"
    presets.mkdir()
    (presets / "hiro.yml").write_text(TINY_HIRO)
    out = tmp_path / "out"
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "1", "--steps", "2000", "--eval-freq", "1000"]
    args += ["--eval-episodes", "1", "--out", str(out), "--jobs", "1", "--hyperparams", str(presets)]
    first = out / "zoo_logs" / f"{ENV_ID}_hiro_seed0" / "hier_td3" / f"{ENV_ID}_1"
    process = subprocess.Popen(
        [sys.executable, "-m", "sb3_hrl.benchmark", *args], cwd=tmp_path, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, start_new_session=True, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not (learn.evaluated_steps(first) and (first / "rl_model_replay_buffer_1000_steps.pkl").is_file()):
            assert process.poll() is None, process.stderr.read().decode()[-3000:]
            assert time.monotonic() < deadline, "no evaluated checkpoint within 5 minutes"
            time.sleep(0.2)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the learn command and its zoo child, as a Ctrl-\ or an OOM kill would
        process.wait()
    csv_path = out / f"{ENV_ID}_hiro_seed0.csv"
    assert not csv_path.exists() and learn.evaluated_steps(first) == {1000}

    assert main(args) == 0
    assert "incomplete: resuming from step 1000" in capsys.readouterr().out
    meta = json.loads((out / f"{ENV_ID}_hiro_seed0.json").read_text())
    (resumed,) = meta["resumed"]
    assert resumed["step"] == 1000 and "-i" in shlex.split(resumed["zoo_command"])
    assert "-i" not in shlex.split(meta["zoo_command"]) and "--save-replay-buffer" in meta["zoo_command"]
    data = learn.read_csv(csv_path)
    assert data["steps"].tolist() == [1000, 2000]  # monotone, no duplicate, up to the budget
    assert np.all(np.diff(data["wall_time_s"]) > 0)
    assert learn.evaluated_steps(first.with_name(f"{ENV_ID}_2")) == {2000}


def test_flop_model_defaults_follow_the_algorithm() -> None:
    """The FLOP model repeats HierarchicalTD3's defaults as its own: they must not drift apart."""
    import inspect

    from sb3_hrl import HierarchicalTD3
    from sb3_hrl.benchmark import flops
    from sb3_hrl.losses import GOALS_PER_STATE, SUBGOALS_PER_GOAL

    algorithm = {k: p.default for k, p in inspect.signature(HierarchicalTD3.__init__).parameters.items()}
    model = {k: p.default for k, p in inspect.signature(flops.hierarchical_step_flops).parameters.items()}
    shared = {k for k in model if k in algorithm}
    assert len(shared) > 20 and {k: model[k] for k in shared} == {k: algorithm[k] for k in shared}
    assert (model["planning_goals_per_state"], model["planning_subgoals_per_goal"]) == (GOALS_PER_STATE, SUBGOALS_PER_GOAL)


def test_results_table_summarises_each_method(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from sb3_hrl.benchmark.results import summary_rows

    empty = re.escape(f"No run of {ENV_ID} in {tmp_path}: expected files {ENV_ID}_<config>_seed<s>.csv")
    with pytest.raises(SystemExit, match=empty):
        main(["results", "--env", ENV_ID, "--out", str(tmp_path), "--first-success"])
    header = ",".join(CSV_COLUMNS)
    for seed, rates in ((0, "0,0,1,1"), (1, "0,0,0,1")):
        rows = [f"{k * 30000},{r},-1,0,{k * 3600}" for k, r in enumerate(rates.split(","), start=1)]
        (tmp_path / f"{ENV_ID}_hiro_seed{seed}.csv").write_text("\n".join([header, *rows]) + "\n")
    for seed, native in ((0, False), (1, True)):
        meta = {"cpu_count": 2, "threads": 1, "bf16": {"native_bf16": native}}
        (tmp_path / f"{ENV_ID}_hiro_seed{seed}.json").write_text(json.dumps(meta))
    (tmp_path / f"{ENV_ID}_hiro_seed0_dynamics.csv").write_text("step\n1\n")  # not a run
    (row,) = summary_rows(ENV_ID, tmp_path)
    assert row["method"] == "HIRO" and row["preset"] == "hiro" and row["precision"] == "float32"
    assert row["seeds"] == "0, 1" and row["steps"] == "120k" and row["first success"] == "90k, 120k"
    assert row["success at the end"] == "1.00" and row["mean, last 50k"] == "0.75"  # 90k and 120k: (1 + 1 + 0 + 1) / 4
    assert row["wall time"] == "4.0 h, 4.0 h"
    assert row["machine"] == "2 cores, 1 thread(s), no native bf16; 2 cores, 1 thread(s), native bf16"  # seed order
    assert main(["results", "--env", ENV_ID, "--out", str(tmp_path)]) == 0
    assert "| HIRO | 0, 1 | hiro | float32 | 120k |" in capsys.readouterr().out
    # A seed still training: its steps and success per seed, not a mean over different points of training.
    (tmp_path / f"{ENV_ID}_hiro_seed2.csv").write_text("\n".join([header, "30000,0,-1,0,3600", "60000,0.5,-1,0,7200"]) + "\n")
    (row,) = summary_rows(ENV_ID, tmp_path)
    assert row["steps"] == "120k, 120k, 60k" and row["first success"] == "90k, 120k, 60k"
    assert row["success at the end"] == "1.00, 1.00, 0.50" and row["mean, last 50k"] == "1.00, 0.50, 0.25"
    assert row["machine"].endswith("; 2 cores, 1 thread(s), native bf16; -")  # a run without its JSON
    for seed in (1, 2):
        (tmp_path / f"{ENV_ID}_hiro_seed{seed}.json").write_text((tmp_path / f"{ENV_ID}_hiro_seed0.json").read_text())
    assert summary_rows(ENV_ID, tmp_path)[0]["machine"] == "2 cores, 1 thread(s), no native bf16"  # once, not per seed


def test_results_windows_average_each_window_per_seed_then_over_seeds(tmp_path: Path, capsys) -> None:
    from sb3_hrl.benchmark.results import window_table

    steps = [1000, 2000, 3000, 4000, 5000]
    write_run(tmp_path, "hiro", 0, steps, [0.0, 1.0, 0.0, 1.0, 1.0])
    write_run(tmp_path, "hiro", 1, [1000, 3000, 5000], [1.0, 1.0, 0.0], eval_freq=2000)  # fewer evaluations
    write_run(tmp_path, "td3_her", 0, steps, [1.0, 1.0, 0.0, 0.0, 0.5])
    columns, rows = window_table(ENV_ID, tmp_path, (2000, 3000))
    assert columns == ("method", "1k-2k", "3k", "4k-5k", "at 5k")
    assert rows == [  # HIRO's 1k-2k: (0.5 + 1.0) / 2 per seed first; pooling the three evaluations would give 0.67
        {"method": "HIRO", "1k-2k": "0.75", "3k": "0.50", "4k-5k": "0.50", "at 5k": "0.50"},
        {"method": "TD3+HER", "1k-2k": "1.00", "3k": "0.00", "4k-5k": "0.25", "at 5k": "0.50"},
    ]
    assert main(["results", "--env", ENV_ID, "--out", str(tmp_path), "--windows", "2000,3000"]) == 0
    assert "| TD3+HER | 1.00 | 0.00 | 0.25 | 0.50 |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="the runs of .* end at 5k; give step counts below that"):
        main(["results", "--env", ENV_ID, "--out", str(tmp_path), "--windows", "2000,5000"])
    with pytest.raises(SystemExit, match=r"a run of .* has no evaluation in 1k-2k; give bounds further apart"):
        main(["results", "--env", ENV_ID, "--out", str(tmp_path), "--windows", "1000,2000"])  # HIRO seed 1: none
    for bad, why in (("3000,2000", "must be positive and increasing"), ("50k", "expected step counts")):
        with pytest.raises(SystemExit):
            main(["results", "--env", ENV_ID, "--out", str(tmp_path), "--windows", bad])
        assert why in capsys.readouterr().err
    write_run(tmp_path, "hiro", 2, steps[:3], [0.0] * 3)  # still training: its windows are not the others'
    with pytest.raises(ValueError, match=r"end at different steps \(3k, 5k\)"):
        window_table(ENV_ID, tmp_path, (2000,))


def write_dated_run(out: Path, config: str, seed: int, success: list[float], **meta) -> None:
    """A finished run of ``write_run`` whose JSON also holds ``meta`` (its start, its recorded precisions)."""
    write_run(out, config, seed, [1000 * (k + 1) for k in range(len(success))], success)
    path = out / f"{ENV_ID}_{config}_seed{seed}.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **meta}))


def test_results_give_precision_variants_of_a_method_one_row_and_a_pre_fix_model_its_own(tmp_path: Path) -> None:
    from sb3_hrl.benchmark.results import summary_rows

    write_dated_run(tmp_path, "aclg_bf16", 0, [0.0, 1.0], started="2026-12-16T11:07:18+00:00")  # bf16 by its preset
    auto = {"gcmr_precision": "float32", "landmark_precision": "float32"}
    write_dated_run(tmp_path, "aclg", 1, [0.0, 0.0], started="2026-12-21T14:35:53+00:00", precisions=auto)
    write_dated_run(tmp_path, "aclg_gcmr", 0, [0.0, 1.0], started="2026-12-20T13:20:14+00:00", precisions=auto)
    write_dated_run(tmp_path, "aclg_gcmr_bf16", 0, [1.0, 1.0], started="2026-12-16T11:07:18+00:00")
    write_dated_run(tmp_path, "td3_her", 0, [0.0, 0.0])
    rows = {row["method"]: row for row in summary_rows(ENV_ID, tmp_path)}
    assert list(rows) == ["ACLG", "ACLG+GCMR", "ACLG+GCMR, before the 0.2.0 model fixes", "TD3+HER"]
    aclg = rows["ACLG"]
    assert (aclg["seeds"], aclg["preset"], aclg["precision"]) == ("0, 1", "aclg_bf16, aclg", "bf16, float32")
    assert aclg["first success"] == "2k, none" and aclg["success at the end"] == "0.50"
    assert (rows["ACLG+GCMR"]["preset"], rows["ACLG+GCMR"]["first success"]) == ("aclg_gcmr", "2k")
    assert rows["ACLG+GCMR, before the 0.2.0 model fixes"]["first success"] == "1k"  # not mixed into the method's row
    assert rows["TD3+HER"]["precision"] == "float32"


def test_the_plot_draws_one_colour_per_method_and_keeps_equal_curves_apart(tmp_path: Path) -> None:
    write_dated_run(tmp_path, "aclg_bf16", 0, [0.0, 0.0, 0.5])
    write_dated_run(tmp_path, "aclg", 1, [0.0, 0.0])  # the same method, a shorter seed
    write_dated_run(tmp_path, "td3_her", 0, [0.0, 0.0, 0.0])
    write_dated_run(tmp_path, "hiro", 0, [0.0, 0.0, 0.0])
    configs = learn.configs_with_results(ENV_ID, tmp_path, None)
    schedule = Schedule(3000, 1000, 1)
    curves = learn.method_curves(ENV_ID, configs, tmp_path, schedule)
    assert {label: [(run.config, run.seed) for run in runs] for label, runs in curves.items()} == {
        "HIRO": [("hiro", 0)], "ACLG": [("aclg_bf16", 0), ("aclg", 1)], "TD3+HER": [("td3_her", 0)]
    }
    (axes,) = learn.curves_figure(ENV_ID, curves, schedule).axes
    legend = [text.get_text() for text in axes.get_legend().get_texts()]
    assert legend == ["HIRO (seed 0)", "ACLG (seeds 0, 1; dashed: fewer seeds)", "TD3+HER (seed 0)"]
    means = [line for line in axes.lines if line.get_linewidth() == 2]
    seeds = [line for line in axes.lines if line.get_linewidth() < 2]
    assert len(seeds) == 2 and all(seed.get_color() == means[1].get_color() for seed in seeds)  # ACLG's seeds
    assert len({line.get_color() for line in means}) == 3 and min(line.get_zorder() for line in means) > seeds[0].get_zorder()
    # HIRO and TD3+HER are 0.0 throughout, as ACLG is at first: each method's curve lies at its own height.
    starts = {line.get_label(): line.get_ydata()[0] for line in means if not line.get_label().startswith("_")}
    assert len(set(starts.values())) == 3 and all(abs(y) <= learn.METHOD_OFFSET for y in starts.values())
    assert [line.get_linestyle() for line in means] == ["-", "-", "--", "-"]  # ACLG dashed where only seed 0 ran
    png, drawn = learn.plot(ENV_ID, configs, tmp_path, schedule)
    assert png.stat().st_size > 0 and drawn == ["aclg", "aclg_bf16", "hiro", "td3_her"]


def test_the_ray_launcher_names_its_install_and_an_unwritable_output_folder(tmp_path: Path, monkeypatch) -> None:
    from sb3_hrl.benchmark import cluster

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(SystemExit, match=r'pip install "sb3-hrl\[ray\]"'):
        cluster.import_ray()
    (tmp_path / "file").write_text("not a folder")
    run = learn.Run(find_config("hiro"), ENV_ID, 0, tmp_path / "file" / "results")
    with pytest.raises(PermissionError, match="storage every node of the cluster sees"):
        cluster.check_writable(run)
    run = learn.Run(find_config("hiro"), ENV_ID, 0, tmp_path / "results")
    assert cluster.latest_evaluation(run) == "no evaluation yet"  # no logs yet
    run.log_dir.mkdir(parents=True)
    run.record_path.write_text(json.dumps({"segments": [{"folder": f"{ENV_ID}_1"}]}))
    run.zoo_folder(f"{ENV_ID}_1").mkdir(parents=True)  # the zoo started, and has evaluated nothing yet
    assert cluster.latest_evaluation(run) == "no evaluation yet"


def _spawned_children(pid: int) -> list[int]:
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(c) for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]


def test_a_killed_benchmark_command_takes_its_measurement_process_with_it() -> None:
    import subprocess
    import time

    script = "import time; from sb3_hrl.benchmark.speed import run_isolated; run_isolated(time.sleep, 120)"
    parent = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 60
    while not _spawned_children(parent.pid) and time.time() < deadline:
        time.sleep(0.2)
    (child,) = _spawned_children(parent.pid)
    parent.kill()
    parent.wait()
    # The child may still be importing (for tens of seconds on a loaded machine); it exits once it is started.
    deadline = time.time() + 60
    while Path(f"/proc/{child}").exists() and time.time() < deadline:
        time.sleep(0.1)
    assert not Path(f"/proc/{child}").exists()


def test_the_gcmr_split_is_the_median_of_within_round_differences() -> None:
    from sb3_hrl.benchmark import terms

    def run(config: str, seed: int, ms: float, bound: float = 0.0) -> dict:
        return {"config": config, "seed": seed, "steps_per_s": 1000 / ms, "sections_s": {"penalty_bound": bound * 0.01}}

    # Round 1 is slow for every configuration alike: differences within a round cancel it.
    runs = [
        run("gcmr", 0, 100.0, bound=3.0), run("gcmr", 1, 200.0, bound=3.0), run("gcmr", 2, 110.0, bound=4.0),
        run("gcmr-no_extra_critic_updates", 0, 60.0), run("gcmr-no_extra_critic_updates", 1, 150.0),
        run("gcmr-no_extra_critic_updates", 2, 70.0),
        run("gcmr-no_gradient_penalty", 0, 40.0), run("gcmr-no_gradient_penalty", 1, 120.0),
        run("gcmr-no_gradient_penalty", 2, 55.0),
        run("gcmr-no_rollout_planning", 0, 90.0), run("gcmr-no_rollout_planning", 1, 190.0),
        run("gcmr-no_rollout_planning", 2, 99.0),
    ]  # fmt: skip
    split = terms.split(runs, steps=10)["gcmr"]
    costs = {name: term["ms_per_step"] for name, term in split["terms"].items()}
    assert costs == pytest.approx({"extra_critic_updates": 40.0, "gradient_penalty": 20.0, "rollout_planning": 10.0})
    assert split["terms"]["extra_critic_updates"]["share_of_step"] == pytest.approx(40.0 / 110.0)
    assert split["penalty_bound_ms"] == pytest.approx(3.0) and split["step_ms"] == pytest.approx(110.0)
    # Only the terms a configuration has get a variant.
    assert [name for name, _ in terms.variants("hiro", {"correction": "hiro"})] == []
    assert [name for name, _ in terms.variants("g", {"correction": "model", "rollout_planning_coef": 1e-4})] == [
        "g-no_rollout_planning", "g-no_model_correction"
    ]


def test_speed_splits_gcmr_into_its_terms(tmp_path: Path, capsys) -> None:
    report_path = tmp_path / "speed.json"
    small = ["--set", "dynamics_kwargs={hidden_size: 16, max_epochs: 1}", "--set", "batch_size=16", "--set", "high_batch_size=16"]
    args = ["speed", "--env", ENV_ID, "--configs", "gcmr", "--steps", "20", "--warmup-steps", "60", "--repeats", "1"]
    assert main([*args, *small, "--threads", "1", "--split-gcmr", "--json", str(report_path)]) == 0
    report = json.loads(report_path.read_text())
    assert {run["config"] for run in report["runs"]} == {
        "td3", "gcmr", "gcmr-no_extra_critic_updates", "gcmr-no_gradient_penalty", "gcmr-no_rollout_planning",
        "gcmr-no_model_correction",
    }  # fmt: skip
    variant = next(run for run in report["runs"] if run["config"] == "gcmr-no_rollout_planning")
    assert "sb3_hrl.gcmr.reward_lipschitz_bound" in variant["timed"] and variant["features_at_start"]["gcmr_active"]
    split = report["summary"]["terms"]["gcmr"]
    assert set(split["terms"]) == {"extra_critic_updates", "gradient_penalty", "rollout_planning", "model_correction"}
    assert split["penalty_bound_ms"] > 0  # L_r is timed in the full run
    assert "planning term" in capsys.readouterr().out
