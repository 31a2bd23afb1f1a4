"""GCMR as one component: when its terms act on the low level, how each is assembled from its loss, which rows a
dynamics-model round reads (and which stay held out), and the model-health record that each round logs and keeps.

The ensemble itself is ``sb3_hrl.dynamics``; the losses are ``sb3_hrl.losses`` (gradient penalty, rollout
planning) and ``sb3_hrl.relabel`` (model-based correction). ``HierarchicalTD3`` asks :class:`GCMRSchedule` whether a
term is due, calls :func:`penalty` in its critic update and :func:`planning_gradient` in its actor update, and
``HierarchicalTD3.train_dynamics`` calls :func:`training_rows` and :func:`train_round` on the callback's schedule.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger
from torch import nn

from sb3_hrl.arguments import integer_parameters
from sb3_hrl.buffers import HierarchicalReplayBuffer, SegmentBatch, StepBatch
from sb3_hrl.dynamics import DynamicsEnsemble, DynamicsFit, holdout_slots
from sb3_hrl.goals import SubgoalScheme
from sb3_hrl.losses import (
    GOALS_PER_STATE,
    PLANNING_CHUNK_ROWS,
    SUBGOALS_PER_GOAL,
    gradient_bound,
    gradient_penalty,
    probe_actions,
    reward_lipschitz_bound,
    rollout_planning_loss,
)

if TYPE_CHECKING:
    from sb3_hrl.hier_td3.policies import HierarchicalPolicy

DYNAMICS_MODEL_KWARGS = tuple(inspect.signature(DynamicsEnsemble).parameters)[2:]
"""The ``dynamics_kwargs`` keys that configure the ensemble (its arguments after the two sizes)."""
DYNAMICS_DATA_DEFAULTS: dict[str, Any] = {"target": "one_step", "recent_samples": 10_000, "max_samples": 50_000}
"""How a round's training rows are chosen (see :func:`training_rows`)."""
DYNAMICS_TARGETS = ("one_step", "segment")
DYNAMICS_INTEGER_KWARGS = tuple(key for key in integer_parameters(DynamicsEnsemble.__init__) if key in DYNAMICS_MODEL_KWARGS) + tuple(
    key for key, value in DYNAMICS_DATA_DEFAULTS.items() if isinstance(value, int)
)
"""The ``dynamics_kwargs`` keys that are counts (an integral float such as ``1e4`` is taken as that integer)."""
HEALTH_COLUMNS = ("step", "holdout_nll", "calibration", "logvar_at_bound", "weight_norm", "holdout_mse", "epochs", "updates")
"""One row per training round in ``HierarchicalTD3.dynamics_history`` (and the learning benchmark's
``<run>_dynamics.csv``)."""


@dataclass(frozen=True)
class GCMRSchedule:
    """When GCMR's two terms act on the low level (``HierarchicalTD3``'s arguments of the same names).

    While GCMR is active (past ``gcmr_start_step`` with a trained model), each env step runs
    ``critic_updates_per_step`` critic updates (WGAN-GP's answer to the penalty's drag), the gradient penalty on every
    ``gradient_penalty_freq``-th critic update and the planning term on every ``rollout_planning_freq``-th actor
    update, as the paper says (the reference's counters fire on every 6th and 11th).
    """

    gradient_penalty_coef: float
    gradient_penalty_freq: int
    critic_updates_per_step: int
    rollout_planning_coef: float
    rollout_planning_freq: int

    def critic_updates(self, active: bool) -> int:
        """Low-level critic updates of one gradient step."""
        return self.critic_updates_per_step if self.gradient_penalty_coef > 0 and active else 1

    def penalty_due(self, n_critic_updates: int, active: bool) -> bool:
        """Whether the critic update numbered ``n_critic_updates`` (from 1) carries the gradient penalty."""
        return self.gradient_penalty_coef > 0 and active and n_critic_updates % self.gradient_penalty_freq == 0

    def planning_due(self, n_actor_updates: int, active: bool) -> bool:
        """Whether the actor update numbered ``n_actor_updates`` (from 1) carries the planning term."""
        return self.rollout_planning_coef > 0 and active and n_actor_updates % self.rollout_planning_freq == 0


def penalty(
    critic: nn.Module,
    dynamics: DynamicsEnsemble,
    scheme: SubgoalScheme,
    batch: StepBatch,
    inputs: th.Tensor,
    generator: th.Generator,
    *,
    probes: int,
    probe_scale: float,
    bound_scale: float,
    gamma: float,
    reward_scale: float,
) -> tuple[th.Tensor, th.Tensor]:
    """The model-inferred gradient penalty on ``probes`` probe actions per batch state, and the L_r it bounds by.

    Probes are uniform over ``probe_scale`` of the normalised action box; L_r_hat is the largest action-gradient
    of the intrinsic reward through the model over them, and the bound sqrt(N) / (1 - gamma) x L_r x
    ``bound_scale`` (see ``sb3_hrl.losses``). Returns (penalty, L_r), both float32.
    """
    n, action_dim = inputs.shape[0] * probes, batch.action.shape[-1]
    actions = probe_scale * probe_actions(n, action_dim, generator, inputs.device)
    lipschitz = reward_lipschitz_bound(
        dynamics,
        scheme,
        batch.observation.repeat(probes, 1),
        batch.achieved_goal.repeat(probes, 1),
        batch.subgoal.repeat(probes, 1),
        actions,
        generator,
        reward_scale,
    ).float()
    bound = gradient_bound(lipschitz, action_dim, gamma, bound_scale)
    return gradient_penalty(critic, inputs.repeat(probes, 1), actions, bound).float(), lipschitz


def planning_gradient(
    policy: HierarchicalPolicy,
    dynamics: DynamicsEnsemble,
    batch: SegmentBatch,
    params: list[th.Tensor],
    generator: th.Generator,
    *,
    coef: float,
    goals_per_state: int = GOALS_PER_STATE,
    subgoals_per_goal: int = SUBGOALS_PER_GOAL,
    target_noise: float,
    target_noise_clip: float,
    autocast: Callable[[], AbstractContextManager[Any]],
    check: Callable[[str, th.Tensor], float],
) -> float | None:
    """Accumulate ``coef`` x OSRP's gradient into ``params``, on the states and final goals of a high-level
    batch (see ``sb3_hrl.losses.rollout_planning_loss``); returns the loss, or None if ``check`` found it not
    finite (skip mode: the caller discards the step).

    A state's ``goals_per_state x subgoals_per_goal`` rows (the paper's 100: 12,800 for 128 states) run in chunks of
    about ``PLANNING_CHUNK_ROWS``, each
    backpropagated at once: the same gradient as one pass, with activations that stay in cache (1.65x faster on
    a CPU) and a fraction of the memory. Subgoals are drawn around pi_hi with std half the range's half-width.
    """
    low, high = policy.subgoal_scheme.bounds(batch.observation.device)
    n_states = len(batch.observation)
    n_chunks = min(n_states, math.ceil(n_states * goals_per_state * subgoals_per_goal / PLANNING_CHUNK_ROWS))
    total = 0.0
    for observation, achieved_goal in zip(batch.observation.chunk(n_chunks), batch.achieved_goal.chunk(n_chunks)):
        with autocast():
            chunk = rollout_planning_loss(
                policy,
                dynamics,
                observation,
                achieved_goal,
                batch.desired_goal,
                generator,
                subgoal_std=0.5 * (high - low) / 2,
                target_noise=target_noise,
                target_noise_clip=target_noise_clip,
                goals_per_state=goals_per_state,
                subgoals_per_goal=subgoals_per_goal,
            ).float()
        weight = len(observation) / n_states
        value = check("osrp_loss", chunk)
        if not np.isfinite(value):
            return None
        total += weight * value
        (coef * weight * chunk).backward(inputs=params)
    return total


@dataclass
class DynamicsRows:
    """A round's ``(state, action) -> state change`` rows and which of them are held out."""

    state: th.Tensor
    action: th.Tensor
    delta: th.Tensor
    holdout: th.Tensor


def training_rows(
    buffers: HierarchicalReplayBuffer, settings: dict[str, Any], holdout_fraction: float, generator: th.Generator
) -> DynamicsRows:
    """The rows of a training round, per ``settings['target']``.

    ``"one_step"`` reads low-level transitions; ``"segment"`` reads high-level segments, pairing the first
    action with the change over the whole segment (the reference code's model, used there as if it were
    one-step). Up to ``max_samples`` rows are all used; past that, the latest ``recent_samples`` plus
    ``max_samples`` drawn at random (the reference's 10,000 + 50,000). A row is held out by its buffer slot, so
    the rows held out in one round are never trained on in another.
    """
    buffer = buffers.low if settings["target"] == "one_step" else buffers.high
    ring = buffer.ring
    if len(ring) <= settings["max_samples"]:
        idx = th.arange(len(ring), device=ring.device)
    else:
        idx = th.cat([ring.latest_indices(settings["recent_samples"]), ring.sample_indices(settings["max_samples"], generator)])
    if settings["target"] == "one_step":
        rows = ring.rows(idx)
        start = th.cat([rows["observation"], rows["achieved_goal"]], dim=-1)
        end = th.cat([rows["next_observation"], rows["next_achieved_goal"]], dim=-1)
        action = rows["action"]
    else:
        batch = buffer.batch(idx)
        start = th.cat([batch.observation, batch.achieved_goal], dim=-1)
        end = th.cat([batch.next_observation, batch.next_achieved_goal], dim=-1)
        action = batch.actions[:, 0]
    return DynamicsRows(start, action, end - start, holdout_slots(idx, holdout_fraction))


def can_train(buffers: HierarchicalReplayBuffer, settings: dict[str, Any], holdout_fraction: float) -> bool:
    """Whether the buffer the model reads holds at least one training and one held-out row."""
    buffer = buffers.low if settings["target"] == "one_step" else buffers.high
    held = holdout_slots(th.arange(len(buffer)), holdout_fraction)
    return bool(held.any()) and not bool(held.all())


def train_round(model: DynamicsEnsemble, rows: DynamicsRows, generator: th.Generator) -> DynamicsFit:
    """One warm-started training round on the rows, judged on their held-out share."""
    return model.fit(rows.state, rows.action, rows.delta, generator, holdout=rows.holdout)


def health_row(step: int, fit: DynamicsFit) -> dict[str, float]:
    """The round's entry of the model-health record (the columns of ``HEALTH_COLUMNS``)."""
    health = fit.health
    values = (step, health.nll, health.calibration, health.logvar_at_bound, health.weight_norm, health.mse, fit.epochs, fit.updates)
    return dict(zip(HEALTH_COLUMNS, values))


def record_fit(logger: Logger, fit: DynamicsFit) -> None:
    """Log a round: its training NLL, its held-out health, its effort and its data."""
    health = fit.health
    logger.record("train/dynamics_nll", fit.nll)
    logger.record("train/dynamics_holdout_mse", health.mse)
    logger.record("dynamics/holdout_nll", health.nll)
    logger.record("dynamics/calibration", health.calibration)
    logger.record("dynamics/logvar_at_bound", health.logvar_at_bound)
    logger.record("dynamics/weight_norm", health.weight_norm)
    logger.record("dynamics/epochs", fit.epochs)
    logger.record("dynamics/updates", fit.updates)
    logger.record("dynamics/n_samples", fit.n_samples)
    logger.record("dynamics/n_holdout", fit.n_holdout)
