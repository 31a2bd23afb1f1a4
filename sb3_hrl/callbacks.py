"""Callbacks that run the schedules of HierarchicalTD3's auxiliary models."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

if TYPE_CHECKING:
    from sb3_hrl.hier_td3 import HierarchicalTD3


class LandmarkGraphCallback(BaseCallback):
    """Landmark schedule of HIGL/ACLG: trains the RND predictor, feeds the novelty queue, refreshes the graph.

    Every env step after ``learning_starts`` the RND predictor takes one step on a batch of low-level buffer
    observations (the reference code trains as many steps at each episode end). At each episode end the
    episode's states, scored by RND, update the novelty queue. From ``landmark_start_step`` on, every
    ``landmark_refresh_freq`` env steps, the model's coverage landmarks and value graph are rebuilt.
    ``HierarchicalTD3`` adds this callback by itself when ``landmark_loss`` is set.

    :param rnd_batch_size: Observations per RND predictor step.
    :param verbose: Verbosity level.
    """

    def __init__(self, rnd_batch_size: int = 128, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rnd_batch_size = rnd_batch_size

    def _init_callback(self) -> None:
        if getattr(self.model, "landmark_loss", None) is None:
            raise ValueError("LandmarkGraphCallback needs a HierarchicalTD3 with landmark_loss set.")
        n_envs = self.training_env.num_envs
        self._episode_obs: list[list[np.ndarray]] = [[] for _ in range(n_envs)]
        self._episode_ag: list[list[np.ndarray]] = [[] for _ in range(n_envs)]

    def _on_step(self) -> bool:
        model = self.model
        self._record_episodes(model)
        low = model.replay_buffer.low
        if model.num_timesteps >= model.learning_starts and len(low) > 0:
            obs = low.ring.data["observation"][low.ring.sample_indices(self.rnd_batch_size, model._generator)]
            self.logger.record("landmarks/rnd_loss", model.rnd.train_step(obs))
        last = model.last_landmark_refresh
        due = last is None or model.num_timesteps - last >= model.landmark_refresh_freq
        if model.num_timesteps >= model.landmark_start_step and due:
            model.refresh_landmarks()
        return True

    def _record_episodes(self, model: HierarchicalTD3) -> None:
        """Collect each env's visited states; score finished episodes with RND and update the queue."""
        new_obs, dones, infos = self.locals["new_obs"], self.locals["dones"], self.locals["infos"]
        for i, done in enumerate(dones):
            terminal = infos[i].get("terminal_observation") if done else None
            obs = terminal if terminal is not None else {key: value[i] for key, value in new_obs.items()}
            self._episode_obs[i].append(obs["observation"])
            self._episode_ag[i].append(obs["achieved_goal"])
            if done:
                states = th.as_tensor(np.array(self._episode_obs[i]), dtype=th.float32, device=model.device)
                goals = th.as_tensor(np.array(self._episode_ag[i]), dtype=th.float32, device=model.device)
                model.novelty_queue.update(states, goals, model.rnd.novelty(states))
                self._episode_obs[i], self._episode_ag[i] = [], []


class DynamicsTrainingCallback(BaseCallback):
    """GCMR's model schedule: a training round of the dynamics ensemble every ``train_freq`` env steps from
    ``start_step`` on (the round logs ``train/dynamics_nll`` and the model's held-out health, ``dynamics/*``, and
    appends it to the model's ``dynamics_history``).

    ``HierarchicalTD3`` adds this callback by itself when a component needs the model; pass one explicitly to
    use another schedule than the model's ``dynamics_train_freq`` / ``dynamics_start_step``.

    :param train_freq: Env steps between rounds; ``None`` reads the model's ``dynamics_train_freq``.
    :param start_step: First env step of a round; ``None`` reads the model's ``dynamics_start_step``.
    :param verbose: Verbosity level.
    """

    def __init__(self, train_freq: int | None = None, start_step: int | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if train_freq is not None and train_freq < 1:
            raise ValueError(f"train_freq must be >= 1, got {train_freq}.")
        self.train_freq, self.start_step = train_freq, start_step

    def _init_callback(self) -> None:
        if getattr(self.model, "dynamics", None) is None:
            raise ValueError(
                "DynamicsTrainingCallback needs a HierarchicalTD3 that uses the dynamics model (correction='model' "
                "or 'foresight', gradient_penalty_coef > 0 or rollout_planning_coef > 0)."
            )

    def _on_step(self) -> bool:
        model = self.model
        freq = model.dynamics_train_freq if self.train_freq is None else self.train_freq
        start = model.dynamics_start_step if self.start_step is None else self.start_step
        last = model.last_dynamics_fit
        if model.num_timesteps >= start and (last is None or model.num_timesteps - last >= freq):
            model.train_dynamics()
            if self.verbose:
                print(f"Dynamics model trained at step {model.num_timesteps}")
        return True
