"""The two levels' actors and critics, and ``predict`` with the current subgoal carried in ``state``."""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_hrl.goals import SubgoalScheme


class HierarchicalState(NamedTuple):
    """What ``predict`` carries between calls, per env: the subgoal in force (goal units, readable for
    plotting), how many steps it has been held, and the achieved goal when the last action was chosen."""

    subgoal: np.ndarray
    steps: np.ndarray
    achieved_goal: np.ndarray


class TwinCritic(nn.Module):
    """``n_critics`` independent Q-networks on [input, action]."""

    def __init__(self, input_dim: int, action_dim: int, net_arch: list[int], activation_fn: type[nn.Module], n_critics: int) -> None:
        super().__init__()
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(input_dim + action_dim, 1, net_arch, activation_fn)) for _ in range(n_critics)
        )

    def forward(self, inputs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        x = th.cat([inputs, actions], dim=-1)
        return tuple(q(x) for q in self.q_networks)

    def q1(self, inputs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](th.cat([inputs, actions], dim=-1))


class LevelNetworks(nn.Module):
    """One TD3 level: a tanh actor into [-1, 1]^action_dim, a twin critic, their targets and optimizers.

    :param input_dim: Size of the level's (flat) input.
    :param action_dim: Size of the level's action (env action for the low level, subgoal for the high).
    :param actor_lr: Actor learning rate.
    :param critic_lr: Critic learning rate.
    :param critic_weight_decay: The critic optimizer's weight decay (the reference code's 1e-4).
    """

    def __init__(
        self,
        input_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        n_critics: int,
        actor_lr: float,
        critic_lr: float,
        optimizer_class: type[th.optim.Optimizer],
        optimizer_kwargs: dict[str, Any],
        critic_weight_decay: float = 0.0,
    ) -> None:
        super().__init__()
        self.actor = nn.Sequential(*create_mlp(input_dim, action_dim, net_arch, activation_fn, squash_output=True))
        self.critic = TwinCritic(input_dim, action_dim, net_arch, activation_fn, n_critics)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_optimizer = optimizer_class(self.actor.parameters(), lr=actor_lr, **optimizer_kwargs)
        critic_kwargs = {**optimizer_kwargs, "weight_decay": critic_weight_decay} if critic_weight_decay else optimizer_kwargs
        self.critic_optimizer = optimizer_class(self.critic.parameters(), lr=critic_lr, **critic_kwargs)


class HierarchicalPolicy(BasePolicy):
    """Two-level goal-conditioned policy.

    The high level maps (observation, achieved_goal, desired_goal) to a subgoal every ``subgoal_freq``
    steps; the low level maps (observation, displacement to the subgoal's target) to the env action.

    :param observation_space: The env's Dict space with ``observation``, ``achieved_goal``, ``desired_goal``.
    :param action_space: The env's Box action space.
    :param lr_schedule: Critic learning rate schedule (both levels).
    :param subgoal_scheme: Relative/absolute subgoals and their range (required; ``None`` is refused with a
        message, for SB3's ``TD3.load``, which builds the policy without it).
    :param subgoal_freq: c, the number of low-level steps per subgoal.
    :param actor_learning_rate: Actor learning rate (both levels).
    :param net_arch: Hidden sizes of every actor and critic, or ``dict(high=[...], low=[...])``.
    :param activation_fn: Activation of the hidden layers.
    :param n_critics: Number of Q-networks per level (clipped double Q: 2).
    :param optimizer_class: Optimizer of every actor and critic.
    :param optimizer_kwargs: Its keyword arguments (default: the fused Adam where available).
    :param critic_weight_decay: The critics' optimizer weight decay (set by ``HierarchicalTD3``).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        subgoal_scheme: SubgoalScheme | None = None,
        subgoal_freq: int = 10,
        actor_learning_rate: float = 1e-4,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        critic_weight_decay: float = 0.0,
    ) -> None:
        if subgoal_scheme is None:
            # SB3's TD3.load on a HierarchicalTD3 zip builds the policy without the scheme HierarchicalTD3 passes.
            raise ValueError(
                "HierarchicalPolicy needs the subgoal_scheme that HierarchicalTD3 builds from the env: a model saved "
                "by HierarchicalTD3 loads with sb3_hrl.HierarchicalTD3.load(path), not with SB3's TD3.load."
            )
        super().__init__(observation_space, action_space, squash_output=True)
        net_arch = [300, 300] if net_arch is None else net_arch
        arch = net_arch if isinstance(net_arch, dict) else {"high": net_arch, "low": net_arch}
        self.net_arch, self.activation_fn, self.n_critics = net_arch, activation_fn, n_critics
        self.subgoal_scheme, self.subgoal_freq, self.actor_learning_rate = subgoal_scheme, subgoal_freq, actor_learning_rate
        if optimizer_kwargs is None:
            # The fused implementation of Adam is one kernel per step instead of one per tensor and operation:
            # about 0.6 ms less per twin-critic step on a CPU, where these small networks are launch-bound.
            optimizer_kwargs = {"fused": True} if optimizer_class in (th.optim.Adam, th.optim.AdamW) else {}
        self.optimizer_class, self.optimizer_kwargs = optimizer_class, optimizer_kwargs
        obs_dim = observation_space["observation"].shape[0]
        goal_dim = subgoal_scheme.dim
        action_dim = action_space.shape[0]
        common = dict(
            activation_fn=activation_fn,
            n_critics=n_critics,
            actor_lr=actor_learning_rate,
            critic_lr=lr_schedule(1),
            optimizer_class=optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            critic_weight_decay=critic_weight_decay,
        )
        self.critic_weight_decay = critic_weight_decay
        self.high = LevelNetworks(obs_dim + 2 * goal_dim, goal_dim, arch["high"], **common)
        self.low = LevelNetworks(obs_dim + goal_dim, action_dim, arch["low"], **common)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            subgoal_scheme=self.subgoal_scheme,
            subgoal_freq=self.subgoal_freq,
            actor_learning_rate=self.actor_learning_rate,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            n_critics=self.n_critics,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            critic_weight_decay=self.critic_weight_decay,
            lr_schedule=self._dummy_schedule,
        )
        return data

    @staticmethod
    def high_input(observation: th.Tensor, achieved_goal: th.Tensor, desired_goal: th.Tensor) -> th.Tensor:
        return th.cat([observation, achieved_goal, desired_goal], dim=-1)

    @staticmethod
    def low_input(observation: th.Tensor, low_level_goal: th.Tensor) -> th.Tensor:
        return th.cat([observation, low_level_goal], dim=-1)

    def propose_subgoal(self, obs: PyTorchObs) -> th.Tensor:
        """Deterministic high-level subgoal in goal units."""
        unit = self.high.actor(self.high_input(obs["observation"], obs["achieved_goal"], obs["desired_goal"]))
        return self.subgoal_scheme.from_unit(unit)

    def low_action(self, observation: th.Tensor, low_level_goal: th.Tensor) -> th.Tensor:
        """Deterministic low-level action in [-1, 1] (the scaled action space, as in SB3's buffers)."""
        return self.low.actor(self.low_input(observation, low_level_goal))

    def act(self, obs: PyTorchObs, subgoal: th.Tensor) -> th.Tensor:
        """Low-level action in [-1, 1] for the subgoal in force."""
        return self.low_action(obs["observation"], self.subgoal_scheme.low_level_goal(subgoal, obs["achieved_goal"]))

    def float_obs(self, observation: dict[str, np.ndarray]) -> tuple[dict[str, th.Tensor], bool]:
        obs, vectorized = self.obs_to_tensor(observation)
        return {key: value.float() for key, value in obs.items()}, vectorized  # type: ignore[union-attr]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, HierarchicalState]:
        """Env actions for a batch of observations; ``state`` carries each env's subgoal clock.

        A new subgoal is proposed at the first call, at an episode start and every ``subgoal_freq`` steps;
        in between the subgoal follows the scheme's transition. TD3 is deterministic, so ``deterministic``
        changes nothing.
        """
        if not isinstance(observation, dict):
            raise ValueError("HierarchicalPolicy expects the goal-conditioned Dict observation.")
        self.set_training_mode(False)
        obs, vectorized = self.float_obs(observation)
        ag = obs["achieved_goal"]
        n = ag.shape[0]
        if state is None:
            held = th.zeros_like(ag)
            steps = np.full(n, self.subgoal_freq, dtype=np.int64)
            prev_ag = ag
        else:
            state = HierarchicalState(*state)
            if np.size(state.steps) != n:
                raise ValueError(
                    f"predict got a state for {np.size(state.steps)} env(s) but observations of {n}: pass the state "
                    "returned for these envs, or state=None to start new subgoals."
                )
            held = th.as_tensor(state.subgoal, device=self.device, dtype=th.float32)
            steps = np.asarray(state.steps, dtype=np.int64)
            prev_ag = th.as_tensor(state.achieved_goal, device=self.device, dtype=th.float32)
        decide = steps >= self.subgoal_freq
        if episode_start is not None:
            if np.size(episode_start) != n:
                raise ValueError(f"predict got episode_start for {np.size(episode_start)} env(s) but observations of {n}.")
            decide |= np.asarray(episode_start, dtype=bool).reshape(n)
        with th.no_grad():
            subgoal = self.subgoal_scheme.transition(held, prev_ag, ag)
            if decide.any():
                mask = th.as_tensor(decide, device=self.device)[:, None]
                subgoal = th.where(mask, self.propose_subgoal(obs), subgoal)
            actions = self.act(obs, subgoal).cpu().numpy()
        actions = self.unscale_action(actions)
        new_state = HierarchicalState(subgoal.cpu().numpy(), np.where(decide, 1, steps + 1), ag.cpu().numpy())
        if not vectorized:
            actions = actions.squeeze(axis=0)
        return actions, new_state

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        raise NotImplementedError("HierarchicalPolicy is stateful: call predict(obs, state, episode_start).")
