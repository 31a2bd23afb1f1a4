"""The benchmark commands: the FLOP model against a hand count, the speed report of a tiny run, the learn
command's CSVs, skipping and plot, and a tiny real zoo run (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_hrl.benchmark.__main__ import main
from sb3_hrl.benchmark.configs import PresetNotFoundError, find_config
from sb3_hrl.benchmark.flops import hierarchical_step_flops, mlp_flops, td3_step_flops
from sb3_hrl.benchmark.learn import CSV_COLUMNS, evaluation_rows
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


def test_speed_report(tmp_path: Path) -> None:
    report_path = tmp_path / "speed.json"
    args = ["speed", "--env", ENV_ID, "--configs", "hiro", "--steps", "60", "--warmup-steps", "40", "--repeats", "1"]
    assert main([*args, "--threads", "1", "--json", str(report_path)]) == 0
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
        assert summary["peak_rss_mb"] > summary["rss_before_model_mb"] > 0
        assert summary["features_at_start"] == [{"learning": True}]
    assert configs["hiro"]["ms_per_step"]["high_update"] > 0 and configs["hiro"]["ms_per_step"]["correction"] > 0
    assert configs["td3"]["ms_per_step"]["high_update"] == 0
    assert report["summary"]["matmul_flops_per_s"] > 1e8


def write_run(out: Path, config: str, seed: int, steps: list[int], success: list[float], eval_freq: int = 1000) -> None:
    """A finished run's CSV and metadata, as the learn command writes them."""
    name = f"{ENV_ID}_{config}_seed{seed}"
    rows = [",".join(CSV_COLUMNS)] + [f"{s},{p},-100,0,{s / 10}" for s, p in zip(steps, success)]
    (out / f"{name}.csv").write_text("\n".join(rows) + "\n")
    (out / f"{name}.json").write_text(json.dumps({"eval_freq": eval_freq, "eval_episodes": 1}))


def test_learn_skips_finished_runs_and_plots(tmp_path: Path) -> None:
    for seed, success in enumerate(([0.0, 0.5], [0.0, 1.0])):
        write_run(tmp_path, "hiro", seed, [1000, 2000], success)
    args = ["learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "2", "--steps", "2000", "--eval-freq", "1000"]
    assert main([*args, "--eval-episodes", "1", "--out", str(tmp_path)]) == 0
    assert not (tmp_path / "zoo_logs").exists()  # nothing was trained
    assert (tmp_path / f"{ENV_ID}_success_rate.png").stat().st_size > 0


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
    meta = json.loads((tmp_path / f"{ENV_ID}_hiro_seed0.json").read_text())
    assert "rl_zoo3.train --algo hier_td3" in meta["zoo_command"]
    assert (tmp_path / f"{ENV_ID}_success_rate.png").is_file()
    mtime = csv_path.stat().st_mtime_ns
    assert main(args) == 0
    assert csv_path.stat().st_mtime_ns == mtime
