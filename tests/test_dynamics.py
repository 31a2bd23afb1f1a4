"""The dynamics ensemble: it fits, routes each sample to one member, and carries gradients."""

import pytest
import torch as th

from sb3_hrl.benchmark.dispatch import DispatchCounter
from sb3_hrl.dynamics import DynamicsEnsemble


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
    assert model.is_trained and result.epochs >= 5
    test_state, test_action, test_delta = linear_system(500, g)
    members = model.n_members
    mean, _ = model(test_state.expand(members, -1, -1), test_action.expand(members, -1, -1))
    mse = ((mean - test_delta) ** 2).mean()
    assert mse < 0.02 * test_delta.pow(2).mean(), mse
    assert result.holdout_mse < 0.02 * delta.pow(2).mean()


def test_scaler_is_fit_on_the_inputs() -> None:
    g = th.Generator().manual_seed(1)
    state, action, delta = linear_system(400, g)
    state = 10 * state + 3
    model = DynamicsEnsemble(3, 2, hidden_size=16, max_epochs=1)
    model.fit(state, action, delta, g)
    assert th.allclose(model.input_mean[:3], state.mean(0), atol=1e-4)
    assert th.allclose(model.input_std[:3], state.std(0), rtol=1e-4)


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
    with pytest.raises(ValueError, match="at least 2 transitions"):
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
