"""GCMR's dynamics-model schedule: which rows a training round reads, which of them stay held out, and the
model-health record that each round logs and keeps.

The ensemble itself is ``sb3_hrl.dynamics``; the losses that use it are ``sb3_hrl.losses`` (gradient penalty,
rollout planning) and ``sb3_hrl.relabel`` (model-based correction). ``HierarchicalTD3.train_dynamics`` calls
:func:`training_rows` and :func:`train_round` on the callback's schedule.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

import torch as th
from stable_baselines3.common.logger import Logger

from sb3_hrl.arguments import integer_parameters
from sb3_hrl.buffers import HierarchicalReplayBuffer
from sb3_hrl.dynamics import DynamicsEnsemble, DynamicsFit, holdout_slots

DYNAMICS_MODEL_KWARGS = tuple(inspect.signature(DynamicsEnsemble).parameters)[2:]
"""The ``dynamics_kwargs`` keys that configure the ensemble (its arguments after the two sizes)."""
DYNAMICS_DATA_DEFAULTS: dict[str, Any] = {"target": "one_step", "recent_samples": 10_000, "max_samples": 50_000}
"""How a round's training rows are chosen (see :func:`training_rows`)."""
DYNAMICS_TARGETS = ("one_step", "segment")
DYNAMICS_INTEGER_KWARGS = integer_parameters(DynamicsEnsemble.__init__) + tuple(
    key for key, value in DYNAMICS_DATA_DEFAULTS.items() if isinstance(value, int)
)
"""The ``dynamics_kwargs`` keys that are counts (an integral float such as ``1e4`` is taken as that integer)."""
HEALTH_COLUMNS = ("step", "holdout_nll", "calibration", "logvar_at_bound", "weight_norm", "holdout_mse", "epochs", "updates")
"""One row per training round in ``HierarchicalTD3.dynamics_history`` (and the learning benchmark's
``<run>_dynamics.csv``)."""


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
