"""GCMR's two model-based training terms of the low level.

- The model-inferred gradient penalty (MGP) keeps the low-level critic's action gradient under the bound
  that the intrinsic reward's Lipschitz constant implies (the paper's Proposition 1):
  ||grad_a Q|| <= sqrt(N) / (1 - gamma) * L_r, with L_r estimated through the dynamics model.
- One-step rollout planning (OSRP) pulls the low-level actor toward actions whose model-predicted next
  state the high-level critic values.

All actions here are in SB3's normalised [-1, 1] units, the units the critics and the dynamics model take,
so the gradients and the bound are measured in the same units.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.goals import SubgoalScheme

if TYPE_CHECKING:
    from sb3_hrl.hier_td3.policies import HierarchicalPolicy


GOALS_PER_STATE = 10
SUBGOALS_PER_GOAL = 10
"""The paper's OSRP sample: each state paired with 10 goals of its batch and each pair with 10 subgoals (the
reference's 12,800 rows for 128 states); ``HierarchicalTD3``'s ``rollout_planning_goals`` and
``rollout_planning_subgoals``."""
PLANNING_CHUNK_ROWS = 2048
"""Rows of one OSRP forward/backward chunk: large enough to fill the matmuls, small enough to stay in cache."""


def probe_actions(n: int, action_dim: int, generator: th.Generator, device: th.device) -> th.Tensor:
    """Actions at which the penalty checks the critic: uniform over the whole normalised box [-1, 1].

    That is the env's full action range, whatever its scale. The reference draws U[-1, 1] in raw units,
    which for the rllab ant (+-30) probes only the centre thirtieth of the range; the paper's text evaluates
    at policy actions. Uniform probes bound the critic's slope wherever a relabeled subgoal may send the policy.
    """
    return (2.0 * th.rand((n, action_dim), generator=generator) - 1.0).to(device)


def reward_lipschitz_bound(
    dynamics: DynamicsEnsemble,
    scheme: SubgoalScheme,
    observation: th.Tensor,
    achieved_goal: th.Tensor,
    subgoal: th.Tensor,
    actions: th.Tensor,
    generator: th.Generator,
    reward_scale: float = 1.0,
) -> th.Tensor:
    """L_r_hat: the largest action-gradient norm of the intrinsic reward through the model over the batch.

    r = -||target(sg, ag) - ag'|| with ag' predicted by the model from (s, a), so the gradient flows from the
    reward through the model into the action. Detached: the bound is a constant of the penalty.
    """
    actions = actions.detach().requires_grad_(True)
    state = th.cat([observation, achieved_goal], dim=-1)
    next_ag = dynamics.predict(state, actions, generator)[:, observation.shape[-1] :]
    reward = reward_scale * scheme.intrinsic_reward(subgoal, achieved_goal, next_ag)
    (grad,) = th.autograd.grad(reward.sum(), actions)
    return th.linalg.vector_norm(grad, dim=-1).max().detach()


def gradient_bound(reward_lipschitz: th.Tensor, action_dim: int, gamma: float, scale: float = 1.0) -> th.Tensor:
    """sqrt(N) / (1 - gamma) * L_r_hat, times ``scale`` (the reference divides by its 2048 probes: scale 1/2048)."""
    return scale * math.sqrt(action_dim) / (1.0 - gamma) * reward_lipschitz


def gradient_penalty(critic: nn.Module, inputs: th.Tensor, actions: th.Tensor, bound: th.Tensor) -> th.Tensor:
    """sum over the twin critics of E[ReLU(||grad_a Q_i(s, sg, a)|| - bound)^2], differentiable in the critic.

    Double backprop: the action gradient is built with ``create_graph=True`` so that the penalty's own
    gradient reaches the critic's weights. Zero for a critic whose slope is everywhere under the bound.
    """
    actions = actions.detach().requires_grad_(True)
    penalty = inputs.new_zeros(())
    for q in critic(inputs, actions):
        (grad,) = th.autograd.grad(q.sum(), actions, create_graph=True)
        penalty = penalty + F.relu(th.linalg.vector_norm(grad, dim=-1) - bound).pow(2).mean()
    return penalty


def rollout_planning_loss(
    policy: HierarchicalPolicy,
    dynamics: DynamicsEnsemble,
    observation: th.Tensor,
    achieved_goal: th.Tensor,
    goals: th.Tensor,
    generator: th.Generator,
    subgoal_std: th.Tensor,
    target_noise: float,
    target_noise_clip: float,
    goals_per_state: int = GOALS_PER_STATE,
    subgoals_per_goal: int = SUBGOALS_PER_GOAL,
) -> th.Tensor:
    """OSRP: -1/2 E[Q_hi(s', g, h(sg, s, s')) + Q_hi(s', g, pi_hi(s', g) + eps)], s' = model(s, pi_lo(s, sg)).

    States and final goals come from the high-level buffer; each state is paired with ``goals_per_state``
    goals drawn from ``goals`` (the batch's final goals; a chunk of the states still draws from all) and each pair with ``subgoals_per_goal`` subgoals sg ~ N(pi_hi(s, g),
    subgoal_std^2), clipped (128 states give the reference's 12,800 rows). The gradient flows from the
    high-level critic through the model into the low-level action, and through pi_hi(s') as well; the caller
    steps only the low-level actor (the high level's min of twin online critics is the judge, not a learner).
    """
    scheme, high, low = policy.subgoal_scheme, policy.high, policy.low
    n = observation.shape[0]
    goal_idx = th.randint(goals.shape[0], (n * goals_per_state,), generator=generator).to(observation.device)
    state_idx = th.arange(n, device=observation.device).repeat_interleave(goals_per_state)
    obs, ag, goal = observation[state_idx], achieved_goal[state_idx], goals[goal_idx]
    with th.no_grad():
        mean = scheme.from_unit(high.actor(policy.high_input(obs, ag, goal)))
    rows = th.arange(obs.shape[0], device=obs.device).repeat_interleave(subgoals_per_goal)
    obs, ag, goal, mean = obs[rows], ag[rows], goal[rows], mean[rows]
    noise = th.randn(mean.shape, generator=generator).to(mean.device)
    subgoal = scheme.clip(mean + subgoal_std * noise)
    action = low.actor(policy.low_input(obs, scheme.low_level_goal(subgoal, ag)))
    next_state = dynamics.predict(th.cat([obs, ag], dim=-1), action, generator)
    next_obs, next_ag = next_state[:, : obs.shape[-1]], next_state[:, obs.shape[-1] :]
    next_inputs = policy.high_input(next_obs, next_ag, goal)
    evolved = scheme.to_unit(scheme.transition(subgoal, ag, next_ag))
    eps = (target_noise * th.randn(evolved.shape, generator=generator).to(evolved.device)).clamp(-target_noise_clip, target_noise_clip)
    proposed = (high.actor(next_inputs) + eps).clamp(-1.0, 1.0)
    q_evolved = th.min(th.cat(high.critic(next_inputs, evolved), dim=1), dim=1).values
    q_proposed = th.min(th.cat(high.critic(next_inputs, proposed), dim=1), dim=1).values
    return -0.5 * (q_evolved.mean() + q_proposed.mean())
