"""GCMR's gradient penalty and rollout planning term."""

import numpy as np
import pytest
import torch as th
from torch import nn

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3
from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.goals import SubgoalScheme
from sb3_hrl.losses import gradient_bound, gradient_penalty, reward_lipschitz_bound, rollout_planning_loss


class LinearTwinCritic(nn.Module):
    """Q_i(s, a) = w_i . a: its action gradient is w_i everywhere."""

    def __init__(self, w1: list[float], w2: list[float]) -> None:
        super().__init__()
        self.w = nn.Parameter(th.tensor([w1, w2]))

    def forward(self, inputs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return tuple((actions @ w)[:, None] for w in self.w)


def test_penalty_is_zero_under_the_bound_and_reduces_a_slope_above_it() -> None:
    inputs, actions = th.zeros(64, 3), 2 * th.rand(64, 2) - 1
    gentle = LinearTwinCritic([0.3, 0.4], [0.0, 0.2])  # slopes 0.5 and 0.2
    assert gradient_penalty(gentle, inputs, actions, th.tensor(1.0)) == 0
    steep = LinearTwinCritic([3.0, 4.0], [0.0, 0.5])  # slopes 5 and 0.5
    penalty = gradient_penalty(steep, inputs, actions, th.tensor(1.0))
    assert th.isclose(penalty, th.tensor(16.0))  # (5 - 1)^2; the second critic is under the bound
    optimizer = th.optim.SGD(steep.parameters(), lr=0.01)
    penalty.backward()
    optimizer.step()
    assert th.linalg.vector_norm(steep.w[0]) < 5.0
    assert th.allclose(steep.w[1], th.tensor([0.0, 0.5]))  # no gradient where the slope is within the bound


class ScaledShift:
    is_trained = True

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        return th.cat([state[:, :1], state[:, 1:] + 2.0 * action], dim=-1)


def test_reward_lipschitz_bound_is_the_models_action_gain() -> None:
    """r = -||ag + sg - (ag + 2a)||: its action gradient has norm 2 wherever the target is not reached."""
    scheme = SubgoalScheme(np.full(2, -10.0), np.full(2, 10.0))
    n = 32
    bound = reward_lipschitz_bound(
        ScaledShift(), scheme, th.zeros(n, 1), th.randn(n, 2), 5 + th.rand(n, 2), 2 * th.rand(n, 2) - 1, th.Generator(), reward_scale=0.5
    )
    assert th.isclose(bound, th.tensor(1.0))
    assert th.isclose(gradient_bound(bound, action_dim=4, gamma=0.95), th.tensor(40.0))


def test_planning_loss_trains_only_the_low_level_actor() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), policy_kwargs=dict(net_arch=[16]), rollout_planning_coef=1.0, seed=0)
    policy = model.policy
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    n = 8
    loss = rollout_planning_loss(
        policy,
        model.dynamics,
        th.rand(n, 1),
        th.randn(n, 2),
        th.randn(n, 2),
        th.Generator().manual_seed(0),
        subgoal_std=th.ones(2),
        target_noise=0.2,
        target_noise_clip=0.5,
        goals_per_state=3,
        subgoals_per_goal=2,
    )
    model._apply_actor_loss(policy.low, loss, "osrp_loss")
    changed = {name for name, p in policy.named_parameters() if not th.equal(p, before[name])}
    # the actor stepped; the targets follow by Polyak averaging; nothing of the high level or the critics moved
    assert {"low.actor.0.weight", "low.actor_target.0.weight"} <= changed
    assert all(name.startswith(("low.actor.", "low.actor_target.", "low.critic_target.")) for name in changed), changed
    untouched = [policy.high, policy.low.critic, model.dynamics]
    assert all(p.grad is None for module in untouched for p in module.parameters())


def test_planning_loss_rows_and_gradient_through_the_model() -> None:
    """The loss depends on the low-level action only through the model's predicted next state."""
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), policy_kwargs=dict(net_arch=[16]), rollout_planning_coef=1.0, seed=0)
    frozen = DynamicsEnsemble(3, 2, hidden_size=8)
    with th.no_grad():
        for layer in frozen.layers:
            layer.weight.zero_()  # predicts a constant change: the action no longer matters
    loss = rollout_planning_loss(
        model.policy, frozen, th.rand(4, 1), th.randn(4, 2), th.randn(4, 2), th.Generator(), th.ones(2), 0.2, 0.5
    )
    grads = th.autograd.grad(loss, list(model.policy.low.actor.parameters()), allow_unused=True)
    assert all(g is None or th.all(g == 0) for g in grads)


class CountingModel(ScaledShift):
    """Records how many rows each prediction takes."""

    def __init__(self) -> None:
        self.rows: list[int] = []

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        self.rows.append(state.shape[0])
        return super().predict(state, action, generator)


def test_the_planning_sample_is_goals_times_subgoals_per_state() -> None:
    model = HierarchicalTD3(
        "MultiInputPolicy", PlaneGoalEnv(), policy_kwargs=dict(net_arch=[16]), rollout_planning_coef=1.0,
        rollout_planning_goals=2, rollout_planning_subgoals=3, learning_starts=10, high_batch_size=4, seed=0,
    )  # fmt: skip
    model.learn(60)
    counting = CountingModel()
    model.dynamics = counting
    params = list(model.policy.low.actor.parameters())
    assert model._rollout_planning_gradient(params, stats={})
    assert sum(counting.rows) == 4 * 2 * 3  # the high-level batch's 4 states, 2 goals each, 3 subgoals per pair


def test_a_planning_sample_of_zero_is_named() -> None:
    with pytest.raises(ValueError, match="rollout_planning_subgoals must be >= 1, got 0"):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), rollout_planning_subgoals=0)
