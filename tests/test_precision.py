"""``"auto"`` precisions: bf16 only where the device multiplies it natively, a warning where it is emulated."""

import warnings

import pytest
import torch as th

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3, precision

GCMR = dict(
    policy_kwargs=dict(net_arch=[16, 16]),
    batch_size=8,
    high_batch_size=8,
    subgoal_freq=4,
    learning_starts=10,
    correction="model",
    gradient_penalty_coef=1.0,
    gradient_penalty_probes=2,
    dynamics_start_step=20,
    dynamics_train_freq=20,
    gcmr_start_step=20,
    dynamics_kwargs=dict(hidden_size=16, max_epochs=2, batch_size=32),
    seed=0,
)


@pytest.fixture(params=[False, True], ids=["emulated", "native"])
def native(request, monkeypatch) -> bool:
    monkeypatch.setattr(precision, "native_bf16", lambda device: request.param)
    return request.param


def test_auto_resolves_to_bf16_only_where_it_is_native(native: bool) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "auto" never warns
        model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    expected = "bfloat16" if native else "float32"
    assert model.gcmr_precision == model.landmark_precision == "auto"
    assert model.precisions == {"gcmr_precision": expected, "landmark_precision": expected}
    with model._gcmr_autocast():
        assert th.is_autocast_enabled("cpu") is native


def test_explicit_bf16_without_native_units_warns_once_and_runs(monkeypatch) -> None:
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR, gcmr_precision="bfloat16", landmark_precision="bfloat16")
        model.learn(30)
    slow = [w for w in caught if "without native bf16" in str(w.message)]
    assert len(slow) == 1
    assert "gcmr_precision and landmark_precision" in str(slow[0].message) and "'auto'" in str(slow[0].message)
    assert model.precisions["gcmr_precision"] == "bfloat16" and model.num_timesteps == 30
    monkeypatch.setattr(precision, "native_bf16", lambda device: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR, gcmr_precision="bfloat16")


def test_a_zip_saved_with_auto_resolves_again_where_it_is_loaded(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(precision, "native_bf16", lambda device: True)
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    assert model.precisions["gcmr_precision"] == "bfloat16"
    model.save(tmp_path / "model.zip")
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    loaded = HierarchicalTD3.load(tmp_path / "model.zip", env=PlaneGoalEnv())
    assert loaded.gcmr_precision == "auto" and loaded.precisions["gcmr_precision"] == "float32"


@pytest.mark.parametrize(("avx512_bf16", "amx", "native"), [(False, False, False), (True, False, True), (False, True, True)])
def test_the_capability_probe_reads_torchs_cpu_flags(monkeypatch, avx512_bf16: bool, amx: bool, native: bool) -> None:
    monkeypatch.setattr(th.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(th.cpu, "_is_amx_tile_supported", lambda: amx)
    cpu = precision.bf16_capability(th.device("cpu"))
    assert cpu["native_bf16"] is native and cpu["cpu_capability"] == th.backends.cpu.get_cpu_capability()
    assert precision.resolve_precisions({"gcmr_precision": "auto"}, th.device("cpu"))["gcmr_precision"] == (
        "bfloat16" if native else "float32"
    )
    with pytest.raises(ValueError, match="Unknown gcmr_precision='float16'"):
        precision.resolve_precisions({"gcmr_precision": "float16"}, th.device("cpu"))
