"""``python -m sb3_hrl.benchmark estimates``: GCMR's terms at reduced sample sizes against their full size."""

import argparse
import json
import warnings
from pathlib import Path

import pytest
import torch

from sb3_hrl import HierarchicalTD3
from sb3_hrl.benchmark import estimates
from sb3_hrl.benchmark.__main__ import main


def test_the_noise_ratio_is_the_variance_a_smaller_sample_adds_over_the_minibatch_variance() -> None:
    """An estimator whose draw at size s is the batch's mean plus noise of variance 1/s per dimension, on batches whose
    means spread with variance 1: the ratio is (1/s + 1/(16 R)) / (1 + 1/(16 R)), R reference draws at size 16."""
    generator = torch.Generator().manual_seed(0)
    dim, reference_draws = 4000, 4
    batches = [torch.randn(dim, generator=generator) for _ in range(12)]

    def estimate(size: int, mean: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        return {"g": mean + torch.randn(dim, generator=generator) / size**0.5}, {"size": float(size)}

    result = estimates.compare(estimate, [1, 4, 16], 16, batches, draws=2, reference_draws=reference_draws)
    table = result["sizes"]
    assert result["full_size"] == {"size_batch_cv": 0.0}  # the same scalar on every batch
    floor = 1 / (16 * reference_draws)
    for size in (1, 4, 16):
        expected = (1 / size + floor) / (1 + floor)
        assert table[str(size)]["g_noise_ratio"] == pytest.approx(expected, rel=0.15)
        assert table[str(size)]["size_ratio"] == pytest.approx(size / 16)
    assert table["1"]["g_cosine"] < table["4"]["g_cosine"] < table["16"]["g_cosine"]


def test_the_window_cosine_grows_with_the_gradients_a_window_accumulates() -> None:
    generator = torch.Generator().manual_seed(1)
    signal = torch.randn(2000, generator=generator)
    gradients = [signal + 3 * torch.randn(2000, generator=generator) for _ in range(20)]
    table = estimates.frequency_table(gradients, 10)
    assert list(table) == ["10", "25", "50"]  # 5, 2 and 1 planning updates in a window of 50 actor updates
    assert table["10"] > table["25"] > table["50"]


@pytest.mark.parametrize(
    ("parse", "text"), [(estimates.parse_rows, "10x0"), (estimates.parse_rows, "10"), (estimates.parse_counts, "2,0")]
)
def test_bad_sizes_are_named(parse, text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=text):
        parse(text)


@pytest.fixture(scope="module")
def aclg_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A short ACLG run on PointMazeU-v0 and a dynamics model refit to its buffer."""
    folder = tmp_path_factory.mktemp("aclg_run")
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", method="aclg", learning_starts=50, seed=0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "landmark_start_step")  # the landmark graph is not what is studied
        model.learn(300)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.pkl")
    argv = ["refit", "--model", str(folder / "model.zip"), "--replay-buffer", str(folder / "buffer.pkl"), "--start", "200"]
    assert main([*argv, "--every", "100", "--out", str(folder / "refit"), "--save-dynamics", str(folder / "dynamics.pt")]) == 0
    return folder / "model.zip", folder / "buffer.pkl", folder / "dynamics.pt"


def _run_inputs(model_zip: Path, buffer: Path, dynamics: Path) -> list[str]:
    """The run that ``estimates`` studies, as its arguments."""
    return ["--model", str(model_zip), "--replay-buffer", str(buffer), "--dynamics", str(dynamics)]


def test_estimates_compares_every_term_on_an_aclg_run(aclg_run, tmp_path: Path, capsys) -> None:
    argv = ["estimates", "--env", "PointMazeU-v0", *_run_inputs(*aclg_run)]
    argv += ["--probes", "1,16", "--planning-rows", "10x10,1x1", "--candidates", "10,2", "--batches", "2", "--draws", "1"]
    argv += ["--reference-draws", "1", "--critic-steps", "2", "--seeds", "1", "--out", str(tmp_path / "estimates")]
    assert main(argv) == 0
    report = json.loads((tmp_path / "estimates.json").read_text())
    penalty = report["penalty"]["table"]
    assert report["step"] == 300 and report["penalty"]["full"] == 16
    assert penalty["1"]["reward_lipschitz_ratio"] <= 1.0  # L_r is a maximum: fewer probes never find a larger one
    if penalty["1"]["penalty_gradient_noise_ratio"] is None:  # a critic under its bound: the TD gradient alone, no noise
        assert penalty["1"]["critic_gradient_noise_ratio"] == 0.0
    else:
        assert penalty["1"]["critic_gradient_noise_ratio"] > 0
    planning = report["planning"]["table"]
    assert set(planning) == {"(10, 10)", "(1, 1)"} and report["planning"]["rows_per_state"]["(1, 1)"] == 1
    # the actor's own gradient dilutes the planning term's sampling noise in the update
    assert planning["(1, 1)"]["actor_gradient_noise_ratio"] < planning["(1, 1)"]["planning_gradient_noise_ratio"]
    critic = report["critic_updates"]["table"]
    assert list(critic) == list(estimates.CRITIC_VARIANTS)
    assert critic["1 update, no penalty"]["drift"] > 0  # two steps of training moved the critic
    correction = report["correction"]["table"]
    assert correction["10"]["distance_to_full"] >= 0
    assert correction["10"]["gain_kept"] == pytest.approx(1.0, abs=0.5)  # another draw of the full size
    out = capsys.readouterr().out
    assert "| probes | L_r ratio |" in out and "| schedule | TD error |" in out


def test_estimates_needs_a_gcmr_method(aclg_run, tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["estimates", "--env", "PointMazeU-v0", "--method", "aclg", *_run_inputs(*aclg_run), "--out", str(tmp_path / "x")])


def test_the_critic_study_keeps_the_fitted_dynamics_model_when_it_reloads_a_gcmr_run(aclg_run, tmp_path: Path) -> None:
    """A GCMR run's zip holds its own dynamics model: reloading the run's networks between schedules must not put it
    in place of the one fitted by ``refit``."""
    _, buffer, dynamics = aclg_run
    run = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", method="aclg_gcmr", learning_starts=50, seed=1)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "landmark_start_step|dynamics_start_step|gcmr_start_step")
        run.learn(100)
    run.save(tmp_path / "gcmr.zip")
    model = estimates.load_gcmr_model("PointMazeU-v0", "aclg_gcmr", tmp_path / "gcmr.zip", buffer, dynamics, seed=0)
    held = estimates.low_batches(model, 1, torch.Generator().manual_seed(0))
    estimates.critic_study(model, tmp_path / "gcmr.zip", steps=1, seeds=1, held=held, probe_seed=0)
    fitted = torch.load(dynamics)
    assert all(torch.equal(value, fitted[key]) for key, value in model.dynamics.state_dict().items())
