"""``python -m sb3_hrl.benchmark refit``: a run's dynamics-model rounds replayed on its saved buffer."""

import csv
import json
from pathlib import Path

import pytest
import torch

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3, gcmr
from sb3_hrl.benchmark.__main__ import main
from test_gcmr import GCMR


@pytest.fixture(scope="module")
def gcmr_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("gcmr_run")
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    model.learn(300)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.pkl")
    return folder / "model.zip", folder / "buffer.pkl"


def refit(run: tuple[Path, Path], out: Path, *extra: str) -> list[dict[str, str]]:
    assert main(["refit", "--model", str(run[0]), "--replay-buffer", str(run[1]), "--out", str(out), *extra]) == 0
    with out.with_suffix(".csv").open() as file:
        return list(csv.DictReader(file))


def test_refit_replays_a_round_at_each_step_and_applies_the_overrides(gcmr_run, tmp_path: Path, capsys, monkeypatch) -> None:
    seen = []
    training_rows = gcmr.training_rows
    monkeypatch.setattr(gcmr, "training_rows", lambda buffers, *args: seen.append(len(buffers.low)) or training_rows(buffers, *args))
    default = refit(gcmr_run, tmp_path / "default")
    assert seen == [150, 250]  # each round reads the buffer as it was at its step
    assert [int(row["step"]) for row in default] == [150, 250]  # the model's dynamics_start_step and _train_freq
    capped = refit(gcmr_run, tmp_path / "capped", "--set", "max_logvar=0.5", "--set", "nll_beta=0", "--every", "50")
    assert [int(row["step"]) for row in capped] == [150, 200, 250, 300]
    assert capped[0]["holdout_nll"] != default[0]["holdout_nll"]
    report = json.loads((tmp_path / "capped.json").read_text())
    assert report["dynamics_kwargs"]["max_logvar"] == 0.5 and report["summary"]["rounds"] == 4
    assert "--set max_logvar=0.5" in report["command"] and "| step | holdout NLL |" in capsys.readouterr().out
    loaded = HierarchicalTD3.load(gcmr_run[0])
    loaded.load_replay_buffer(gcmr_run[1])
    assert len(loaded.replay_buffer.low.ring) == 300  # the saved buffer is untouched


def test_refit_names_a_key_that_is_not_a_dynamics_setting(gcmr_run, tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match=r"--set \['critic_loss'\]: not dynamics_kwargs keys"):
        refit(gcmr_run, tmp_path / "bad", "--set", "critic_loss=huber")


def test_refit_times_each_round_and_saves_the_last_ensemble(gcmr_run, tmp_path: Path) -> None:
    rows = refit(gcmr_run, tmp_path / "timed", "--every", "50", "--save-dynamics", str(tmp_path / "dynamics.pt"))
    assert all(float(row["seconds"]) > 0 for row in rows)
    assert [int(row["rows"]) for row in rows] == [150, 200, 250, 300]  # under max_samples a round reads the whole buffer
    summary = json.loads((tmp_path / "timed.json").read_text())["summary"]
    assert summary["full_data_rows"] == 300 and summary["full_data_rounds"] == 1
    assert summary["full_data_env_step_ms"] is None  # one round is not a median
    state = torch.load(tmp_path / "dynamics.pt")
    assert int(state["n_fits"]) == 4  # warm-started round after round, as a run trains it
    model = HierarchicalTD3.load(gcmr_run[0])
    model.dynamics.load_state_dict(state)
    assert model.dynamics.is_trained


def test_refit_fits_a_model_for_a_run_that_trains_none(tmp_path: Path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "correction": "hiro", "gradient_penalty_coef": 0.0, "rollout_planning_coef": 0.0})
    assert not model.uses_dynamics
    model.learn(300)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    rows = refit((tmp_path / "model.zip", tmp_path / "buffer.pkl"), tmp_path / "out", "--save-dynamics", str(tmp_path / "d.pt"))
    assert [int(row["step"]) for row in rows] == [150, 250]  # the run's own (unused) dynamics_start_step and _train_freq
    assert int(torch.load(tmp_path / "d.pt")["layers.0.weight"].shape[0]) == 5  # HierarchicalTD3's default n_members
