"""The soak command: its records of memory, buffer rows, structure sizes and weight health, on a tiny run of the
shipped ACLG+GCMR preset with every feature switched on early."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch as th

from sb3_hrl.benchmark.__main__ import main
from sb3_hrl.benchmark.configs import parse_overrides
from sb3_hrl.benchmark.soak import SIZE_KEYS, non_finite_weights

ENV_ID = "PointMazeU-v0"
TINY_EARLY = {
    "policy_kwargs": "{net_arch: [16]}",
    "buffer_size": 1000,
    "high_buffer_size": 200,
    "learning_starts": 50,
    "batch_size": 16,
    "high_batch_size": 8,
    "landmark_start_step": 100,
    "landmark_refresh_freq": 50,
    "n_coverage_landmarks": 4,
    "n_novelty_landmarks": 4,
    "adjacency_train_freq": 100,
    "adjacency_epochs": 1,
    "dynamics_start_step": 100,
    "dynamics_train_freq": 100,
    "gcmr_start_step": 100,
    "dynamics_kwargs": "{hidden_size: 16, max_epochs: 2}",
}


@pytest.fixture(scope="module")
def soak_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, float]]]:
    out = tmp_path_factory.mktemp("soak") / "soak"
    overrides = [item for key, value in TINY_EARLY.items() for item in ("--set", f"{key}={value}")]
    args = ["soak", "--env", ENV_ID, "--config", "aclg_gcmr", "--steps", "300", "--every", "100", "--threads", "1"]
    assert main([*args, *overrides, "--out", str(out)]) == 0
    lines = out.with_suffix(".csv").read_text().splitlines()
    rows = [dict(zip(lines[0].split(","), map(float, line.split(",")))) for line in lines[1:]]
    return out, rows


def test_soak_records_every_interval(soak_run) -> None:
    out, rows = soak_run
    assert [row["steps"] for row in rows] == [100, 200, 300]
    assert all(row["steps_per_s"] > 0 and row["rss_mb"] > row["buffer_mb"] > 0 for row in rows)
    # To the CSV's 6 significant digits (two decimals once the RSS passes 1,000 MiB, as in a long test session).
    assert all(row["rss_minus_buffer_mb"] == pytest.approx(row["rss_mb"] - row["buffer_mb"], rel=2e-5, abs=1e-3) for row in rows)
    # Written rows grow with the steps (one low-level row per step, SB3 stores a step after its callback).
    low = [row["buffer_mb"] for row in rows]
    assert low[0] < low[1] < low[2]
    assert all(row["non_finite_weights"] == 0 and row["skipped_updates"] == 0 for row in rows)
    final = rows[-1]
    # The model's schedules run before the recorder's callback of the same step: the graph is built at step 100
    # from the coverage landmarks (novelty ones join at the first episode end), and the dynamics model trains at
    # 100 (its start step), 200 and 300; the penalty and the planning term apply once it is trained.
    assert final["landmarks"] == 4 and final["novelty_queue"] == 0
    assert final["adjacency_cells"] > 0 and final["adjacency_pairs"] > 0
    assert rows[0]["landmarks"] == 4
    assert [row["dynamics_fits"] for row in rows] == [1, 2, 3]
    assert [row["gcmr_active"] for row in rows] == [1, 1, 1]


def test_soak_report(soak_run) -> None:
    out, rows = soak_run
    report = json.loads(out.with_suffix(".json").read_text())
    summary = report["summary"]
    assert summary["steps"] == 300 and summary["max_non_finite_weights"] == 0
    assert set(summary["max_sizes"]) == set(SIZE_KEYS)
    assert summary["max_sizes"]["landmarks"] == 4
    assert report["overrides"]["policy_kwargs"] == {"net_arch": [16]}
    assert report["command"].startswith("python -m sb3_hrl.benchmark soak --env PointMazeU-v0 --config aclg_gcmr")
    assert "--set buffer_size=1000" in report["command"]
    assert out.with_suffix(".png").stat().st_size > 0


def test_non_finite_weights_counts_a_planted_nan_but_not_the_open_state_bounds() -> None:
    from sb3_hrl import HierarchicalTD3

    model = HierarchicalTD3("MultiInputPolicy", ENV_ID, policy_kwargs={"net_arch": [8]}, gradient_penalty_coef=1.0)
    assert th.isinf(model.dynamics.state_low).all()  # +-inf until the first fit: by design, not counted
    assert non_finite_weights(model) == 0
    with th.no_grad():
        next(model.policy.parameters()).view(-1)[:3] = float("nan")
        next(model.dynamics.parameters()).view(-1)[0] = float("inf")
    assert non_finite_weights(model) == 4


def test_overrides_are_yaml_and_bad_ones_name_the_form() -> None:
    assert parse_overrides(["a=1e-3", "b=null", "c=[1, 2]", "d=x=y"]) == {"a": 1e-3, "b": None, "c": [1, 2], "d": "x=y"}
    with pytest.raises(SystemExit, match="key=value"):
        parse_overrides(["critic_updates_per_step"])
