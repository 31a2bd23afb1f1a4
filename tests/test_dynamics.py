"""The dynamics ensemble: it fits, routes each sample to one member, carries gradients, and stays healthy over a
run's warm-started rounds."""

from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_hrl.benchmark.dispatch import DispatchCounter
from sb3_hrl.dynamics import DynamicsEnsemble, holdout_slots


def linear_system(n: int, generator: th.Generator) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    a = th.tensor([[0.3, -0.2, 0.0], [0.1, 0.2, -0.3], [0.0, 0.4, 0.1]])
    b = th.tensor([[0.5, 0.0, -0.5], [0.0, 1.0, 0.5]])
    state = th.randn(n, 3, generator=generator)
    action = 2 * th.rand(n, 2, generator=generator) - 1
    return state, action, state @ a + action @ b


def test_ensemble_fits_a_linear_system() -> None:
    g = th.Generator().manual_seed(0)
    state, action, delta = linear_system(3000, g)
    model = DynamicsEnsemble(3, 2, hidden_size=64, learning_rate=3e-3, batch_size=256, max_epochs=40)
    result = model.fit(state, action, delta, g)
    assert model.is_trained and result.updates > 0
    test_state, test_action, test_delta = linear_system(500, g)
    mean = model.mean_delta(test_state, test_action)
    mse = ((mean - test_delta) ** 2).mean()
    assert mse < 0.02 * test_delta.pow(2).mean(), mse
    assert result.holdout_mse < 0.02  # in units of the targets' variance (normalised targets)


def test_scalers_are_fit_and_predictions_come_back_in_state_units() -> None:
    g = th.Generator().manual_seed(1)
    state, action, delta = linear_system(1000, g)
    state, delta = 10 * state + 3, 50.0 * delta + 7.0
    model = DynamicsEnsemble(3, 2, hidden_size=32, max_epochs=30)
    model.fit(state, action, delta, g)
    assert th.allclose(model.input_mean[:3], state.mean(0), atol=1e-4)
    assert th.allclose(model.input_std[:3], state.std(0), rtol=1e-4)
    assert th.allclose(model.target_std, delta.std(0), rtol=0.1)
    error = (model.mean_delta(state, action).mean(0) - delta).abs().mean()
    assert error < 0.1 * delta.std(0).mean()


def test_each_sample_is_predicted_by_one_member() -> None:
    """Members output distinct constants: every row must carry exactly one of them, all members in use."""
    model = DynamicsEnsemble(2, 1, n_members=4, hidden_size=8)
    with th.no_grad():
        out = model.layers[-1]
        out.weight.zero_()
        out.bias.zero_()
        out.bias[:, 0, :2] = th.arange(4.0)[:, None]  # mean of member b is b
        out.bias[:, 0, 2:] = -50.0  # log-variance at its floor: negligible noise
    delta = model.sample_delta(th.zeros(1001, 2), th.zeros(1001, 1), th.Generator().manual_seed(0))
    assert delta.shape == (1001, 2)
    member = delta[:, 0].round()
    assert th.allclose(delta[:, 0], member, atol=0.05) and th.equal(delta[:, 0].round(), delta[:, 1].round())
    counts = th.bincount(member.long(), minlength=4)
    assert counts.min() >= 1001 // 4 - 3 and counts.sum() == 1001  # equal shares, padding aside


def test_prediction_is_differentiable_in_the_action() -> None:
    model = DynamicsEnsemble(3, 2, hidden_size=8)
    action = th.zeros(5, 2, requires_grad=True)
    model.predict(th.randn(5, 3), action, th.Generator().manual_seed(0)).sum().backward()
    assert action.grad is not None and action.grad.abs().sum() > 0


def test_predictions_are_clipped_to_the_widened_training_range() -> None:
    g = th.Generator().manual_seed(2)
    state, action, delta = linear_system(200, g)
    model = DynamicsEnsemble(3, 2, hidden_size=8, max_epochs=1)
    model.fit(state, action, delta, g)
    far = model.predict(th.full((4, 3), 1e3), action[:4], g)
    assert th.all(far <= model.state_high) and th.allclose(model.state_high, state.max(0).values * 1.5 - 0.5 * state.min(0).values)


def test_bad_settings_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="holdout_fraction"):
        DynamicsEnsemble(3, 2, holdout_fraction=1.0)
    with pytest.raises(ValueError, match="n_members"):
        DynamicsEnsemble(3, 2, n_members=0)
    with pytest.raises(ValueError, match="stop_metric"):
        DynamicsEnsemble(3, 2, stop_metric="loss")
    with pytest.raises(ValueError, match="max_updates"):
        DynamicsEnsemble(3, 2, max_updates=0)
    with pytest.raises(ValueError, match=r"nll_beta'\] must be in \[0, 1\], got 2"):
        DynamicsEnsemble(3, 2, nll_beta=2)
    with pytest.raises(ValueError, match=r"min_logvar'\] must be below dynamics_kwargs\['max_logvar'\], got 1.0 and 0.5"):
        DynamicsEnsemble(3, 2, min_logvar=1.0, max_logvar=0.5)
    with pytest.raises(ValueError, match="at least one training and one held-out transition"):
        DynamicsEnsemble(3, 2).fit(th.zeros(1, 3), th.zeros(1, 2), th.zeros(1, 3), th.Generator())


def test_is_trained_is_answered_on_the_host() -> None:
    """is_trained is asked at every update: it must not read the n_fits buffer (a GPU sync), except once after a load."""
    g = th.Generator().manual_seed(0)
    model = DynamicsEnsemble(3, 2, hidden_size=8, max_epochs=1)
    model.fit(*linear_system(200, g), g)
    fresh = DynamicsEnsemble(3, 2, hidden_size=8, max_epochs=1)
    counter = DispatchCounter()
    with counter:
        assert model.is_trained and not fresh.is_trained
    assert dict(counter.syncs) == {}
    fresh.load_state_dict(model.state_dict())
    with counter:
        assert fresh.is_trained and fresh.is_trained
    assert dict(counter.syncs) == {"all": 1}


def noisy_linear_system(n: int, generator: th.Generator, noise: float = 0.3) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    state, action, delta = linear_system(n, generator)
    return state, action, delta + noise * th.randn(delta.shape, generator=generator)


def test_health_is_calibrated_after_a_fit_and_reads_a_saturated_variance() -> None:
    g = th.Generator().manual_seed(3)
    model = DynamicsEnsemble(3, 2, hidden_size=32, batch_size=128, max_epochs=30)
    fit = model.fit(*noisy_linear_system(2000, g), g)
    assert 0.7 < fit.health.calibration < 1.4 and fit.health.logvar_at_bound == 0.0
    assert fit.health.weight_norm > 0 and fit.n_holdout == 400 and fit.n_samples == 1600
    with th.no_grad():
        model.layers[-1].bias[:, :, 3:] = 1e3  # every raw log-variance far past the soft cap
    saturated = model.health(*noisy_linear_system(500, g))
    assert saturated.logvar_at_bound == 1.0 and saturated.calibration < fit.health.calibration


def test_nll_stop_rolls_each_member_back_to_its_best_check() -> None:
    """On 60 noisy rows a wide model overfits within a few epochs: the held-out NLL turns up. The NLL stop keeps each
    member's best weights; the MSE stop, trained as long, ends overconfident."""
    data = noisy_linear_system(60, th.Generator().manual_seed(4), noise=0.5)
    kwargs = dict(hidden_size=128, batch_size=16, max_epochs=60, patience=60, learning_rate=1e-2, weight_decay=0.0)
    fits = {}
    for metric in ("nll", "mse"):
        g = th.Generator().manual_seed(5)
        model = DynamicsEnsemble(3, 2, stop_metric=metric, **kwargs)
        fits[metric] = model.fit(*data, g)
    assert fits["nll"].epochs == fits["mse"].epochs == 60
    assert fits["nll"].health.nll < fits["mse"].health.nll - 1.0
    assert fits["mse"].health.calibration > 2 * fits["nll"].health.calibration


def test_held_out_rows_are_never_trained_on() -> None:
    """With the same generator and no rollback, changing the held-out targets leaves the trained weights unchanged."""
    state, action, delta = linear_system(300, th.Generator().manual_seed(6))
    holdout = holdout_slots(th.arange(300), 0.2)
    weights = []
    for shift in (0.0, 100.0):
        g = th.Generator().manual_seed(7)
        th.manual_seed(0)  # the same initial weights
        model = DynamicsEnsemble(3, 2, hidden_size=8, max_epochs=3, patience=10, stop_metric="mse")
        model.fit(state, action, delta + shift * holdout[:, None], g, holdout=holdout)
        weights.append([p.detach().clone() for p in model.parameters()])
    assert all(th.equal(a, b) for a, b in zip(*weights))


def test_holdout_slots_are_a_fixed_share_of_the_slots() -> None:
    slots = th.arange(20_000)
    mask = holdout_slots(slots, 0.2)
    assert 0.19 < mask.float().mean() < 0.21
    order = th.randperm(20_000, generator=th.Generator().manual_seed(8))
    assert th.equal(holdout_slots(order, 0.2), mask[order])
    assert not mask[:5].all() and mask[:50].any()  # spread over the buffer, not a block


def test_max_updates_bounds_a_round() -> None:
    g = th.Generator().manual_seed(9)
    model = DynamicsEnsemble(3, 2, hidden_size=8, batch_size=32, max_updates=7, patience=50)
    fit = model.fit(*linear_system(400, g), g)
    assert fit.updates == 7 and fit.epochs == 1


def test_weight_decay_pulls_the_weights_toward_zero() -> None:
    g = th.Generator().manual_seed(10)
    state, action, delta = linear_system(64, g)
    rows = th.arange(64).expand(5, 64)
    grads = []
    for decay in (0.0, 0.1):
        th.manual_seed(0)  # the same initial weights
        model = DynamicsEnsemble(3, 2, hidden_size=8, weight_decay=decay)
        model.loss(state[rows], action[rows], delta[rows]).backward()
        grads.append((model.layers[1].weight.grad.clone(), model.layers[1].weight.detach()))
    (plain, weight), (decayed, _) = grads
    assert th.allclose(decayed - plain, 0.1 * weight, atol=1e-6)


ANT_ROWS = Path(__file__).parent / "data" / "antmaze_u_rows.npz"
"""Every 5th low-level transition (state, action, state change; float16) of the first 40k steps of an ACLG+GCMR
learning run on AntMazeU-v0, in the order they were collected: random actions, then the learning policy's gait,
whose joint-velocity changes are heavy-tailed (median kurtosis 15 over the outputs, some above 100)."""


def twenty_rounds(**kwargs) -> list:
    """The run's regime on those rows: a warm-started round on the growing buffer, held out by slot, 20 times.
    The width and the bound on a round's Adam steps are cut to fit CI."""
    rows = np.load(ANT_ROWS)
    state, action, delta = (th.as_tensor(rows[key], dtype=th.float32) for key in ("state", "action", "delta"))
    th.manual_seed(0)
    model = DynamicsEnsemble(state.shape[1], action.shape[1], hidden_size=32, batch_size=128, max_updates=300, **kwargs)
    generator = th.Generator().manual_seed(0)
    healths = []
    for round_ in range(20):
        n = 2000 + 300 * round_
        healths.append(model.fit(state[:n], action[:n], delta[:n], generator, holdout=holdout_slots(th.arange(n), 0.2)).health)
    return healths


def test_twenty_warm_started_rounds_on_a_real_ant_stream_stay_healthy() -> None:
    healths = twenty_rounds()
    for round_, health in enumerate(healths):
        assert 0.5 <= health.calibration <= 2.0, (round_, health)
        assert health.logvar_at_bound < 0.05, (round_, health)
    norms = [health.weight_norm for health in healths]
    assert norms[-1] < 1.5 * norms[0] and norms[-1] < 1.1 * norms[9], norms


def test_the_plain_nll_under_the_reference_cap_saturates_on_the_same_stream() -> None:
    """Why the defaults use beta-NLL and a wider cap: the plain NLL under the reference's cap of 0.5 (the previous
    defaults) stops fitting the means of the heavy-tailed outputs and pins their variance at the cap (measured:
    9% of the held-out outputs at round 0, 15% at round 19, with the weight norm still growing)."""
    healths = twenty_rounds(nll_beta=0.0, max_logvar=0.5, weight_decay=5e-5)
    assert healths[-1].logvar_at_bound > 0.10 and healths[0].logvar_at_bound > 0.05
    assert healths[-1].weight_norm > 1.5 * healths[0].weight_norm


def test_uniform_sample_noise_is_one_sided() -> None:
    """The reference's mu + U[0, 1) * sigma never falls below the member's mean; the Gaussian does."""
    below = {}
    for noise in ("gaussian", "uniform"):
        model = DynamicsEnsemble(2, 1, n_members=1, hidden_size=8, sample_noise=noise)
        with th.no_grad():
            model.layers[-1].bias[:, 0, 2:] = 0.0  # log-variance near 0 before the soft bounds
        state, action = th.randn(500, 2), th.randn(500, 1)
        mean = model.mean_delta(state, action)[0]
        below[noise] = float((model.sample_delta(state, action, th.Generator().manual_seed(0)) < mean - 1e-6).float().mean())
    assert below["uniform"] == 0.0 and 0.3 < below["gaussian"] < 0.7


def test_beta_nll_keeps_the_best_variance_and_weights_the_mean_by_the_variance() -> None:
    """beta-NLL's weight var^beta is not differentiated: the log-variance's gradient still vanishes where the
    variance equals the squared error, and the mean's gradient is the plain NLL's times var^beta."""
    grads = {}
    for beta in (0.0, 0.5):
        model = DynamicsEnsemble(1, 1, n_members=1, hidden_size=4, nll_beta=beta, weight_decay=0.0)
        with th.no_grad():
            model.layers[-1].weight.zero_()
            model.layers[-1].bias[:] = th.tensor([0.0, 0.0])  # mean 0, raw log-variance 0
        model.zero_grad()
        logvar = float(model(th.zeros(1, 1, 1), th.zeros(1, 1, 1))[1].detach())
        target = th.full((1, 1, 1), float(np.exp(0.5 * logvar)))  # squared error = the predicted variance
        model.loss(th.zeros(1, 1, 1), th.zeros(1, 1, 1), target).backward()
        grads[beta] = model.layers[-1].bias.grad[0, 0].clone()
    assert abs(float(grads[0.5][1])) < 1e-6 and abs(float(grads[0.0][1])) < 1e-6
    assert float(grads[0.5][0]) == pytest.approx(float(grads[0.0][0]) * np.exp(0.5 * logvar), rel=1e-5)
    assert abs(float(grads[0.0][0])) > 0.1
