"""HierarchicalTD3: a two-level goal-conditioned TD3 (HIRO and its descendants) on SB3's TD3."""

from __future__ import annotations

import functools
import inspect
import io
import pathlib
import warnings
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from sb3_hrl import gcmr
from sb3_hrl.arguments import accepts_integral_floats, integer_parameters, integral_arguments
from sb3_hrl.adjacency import AdjacencyMemory, AdjacencyNetwork, fit_adjacency
from sb3_hrl.buffers import HierarchicalReplayBuffer, SegmentBatch, SegmentRecorder, StepBatch
from sb3_hrl.callbacks import DynamicsTrainingCallback, LandmarkGraphCallback
from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.envs.make import make_env, missing_wrappers
from sb3_hrl.gcmr import DYNAMICS_DATA_DEFAULTS, DYNAMICS_INTEGER_KWARGS, DYNAMICS_MODEL_KWARGS, DYNAMICS_TARGETS
from sb3_hrl.goals import SubgoalScheme, check_goal_env_spaces
from sb3_hrl.guidance import LANDMARK_LOSSES, adjacency_constraint, landmark_guidance
from sb3_hrl.hier_td3.policies import HierarchicalPolicy, LevelNetworks
from sb3_hrl.hier_td3.save_util import (
    POLICY_STATE_DICTS,
    auxiliary_networks,
    check_saved_model,
    warn_changed_dynamics_defaults,
    write_atomically,
)
from sb3_hrl.landmarks import LandmarkGraph, NoveltyQueue, RandomNetworkDistillation, select_coverage_landmarks
from sb3_hrl.precision import PRECISIONS, resolve_precisions
from sb3_hrl.methods import accepts_method
from sb3_hrl.relabel import CORRECTIONS, SOFT_RELABEL_NORMS, RelabelContext, soft_relabel
from sb3_hrl.version import __version__

SelfHierarchicalTD3 = TypeVar("SelfHierarchicalTD3", bound="HierarchicalTD3")

CRITIC_LOSSES = {"mse": F.mse_loss, "huber": F.smooth_l1_loss}
TARGET_UPDATES = ("actor", "critic")


class HierarchicalTD3(TD3):
    """Goal-conditioned hierarchical TD3 (HIRO: Nachum et al. 2018, "Data-Efficient Hierarchical RL").

    A high level proposes a subgoal every ``subgoal_freq`` steps from (observation, achieved_goal,
    desired_goal) and learns from the env reward summed over the segment; a low level acts to reach the
    subgoal and learns from the intrinsic reward -||target - ag'||. Replay is two buffers: single steps for
    the low level and c-step segments for the high level, whose subgoals are relabelled by off-policy
    correction at sampling time.

    The low-level settings use SB3's TD3 names (``learning_rate``, ``gamma``, ``batch_size``,
    ``policy_delay``...); the high level's have a ``high_`` prefix. Exploration noise is given in env units
    (action units for the low level, goal units for the high level), as in the papers; target policy
    smoothing noise is in SB3's normalised [-1, 1] units.

    :param policy: ``"MultiInputPolicy"`` or a ``HierarchicalPolicy`` subclass.
    :param env: A goal-conditioned env (Dict observation with observation/achieved_goal/desired_goal) or its id, which
        is built as the zoo builds it (``sb3_hrl.make_env``: the registered env with its task's wrappers).
    :param method: A method of the lineage (``"hiro"``, ``"hrac"``, ``"higl"``, ``"aclg"``, ``"gcmr"``, ``"aclg_gcmr"``,
        ``"aclg_gcmr_fast"`` or ``"aclg_gcmr_reference"``): its settings on ``env`` (see ``sb3_hrl.method_kwargs``) replace the defaults
        below, and the arguments given explicitly replace those. ``None``: the defaults below (HIRO's core).
    :param learning_rate: Critic learning rate of both levels (schedule allowed).
    :param actor_learning_rate: Actor learning rate of both levels.
    :param buffer_size: Low-level buffer capacity in env steps.
    :param high_buffer_size: High-level buffer capacity in segments.
    :param learning_starts: Env steps of uniformly random subgoals and actions before learning starts.
    :param batch_size: Low-level minibatch size.
    :param high_batch_size: High-level minibatch size.
    :param tau: Soft target update rate of both levels.
    :param gamma: Low-level discount.
    :param high_gamma: High-level discount (per subgoal decision).
    :param train_freq: Low-level update frequency (SB3 semantics).
    :param gradient_steps: Low-level gradient steps per update.
    :param high_train_freq: One high-level gradient step every this many env steps.
    :param policy_delay: Low-level critic updates per actor (and target) update.
    :param high_policy_delay: High-level critic updates per actor (and target) update.
    :param target_policy_noise: Std of the low level's target smoothing noise, normalised [-1, 1] units
        (TD3's 0.2 of the action range; the reference code adds 0.2 in raw units, 0.0067 of the Ant's range).
    :param target_noise_clip: Clip of the low level's target smoothing noise, normalised units.
    :param high_target_policy_noise: The same for the high level (normalised subgoal units: 0.2 of a +-10
        range is 2 goal units; the reference's raw 0.2 is 0.02 here).
    :param high_target_noise_clip: Clip of the high level's target smoothing noise, normalised units.
    :param subgoal_freq: c, env steps per subgoal.
    :param relative_subgoals: Relative subgoals (a desired change of achieved goal) or absolute ones.
    :param subgoal_range: Half-width of the subgoal box (scalar or per goal dimension); ``None`` derives it
        from the achieved-goal bounds (see ``SubgoalScheme.from_goal_space``).
    :param subgoal_centre: Absolute subgoals: the centre of the subgoal box (per goal dimension); ``None`` takes the
        centre of the achieved-goal space.
    :param high_reward_scale: Factor on the env reward summed over a segment (paper: 0.1).
    :param low_reward_scale: Factor on the intrinsic reward.
    :param high_noise_sigma: Std of the Gaussian exploration noise on subgoals, goal units.
    :param low_noise_sigma: Std of the Gaussian exploration noise on actions, action units.
    :param correction: Relabeling of high-level samples (see ``sb3_hrl.relabel``): ``"hiro"``, ``"model"``
        (GCMR's model-based correction), ``"hac"`` (hindsight), ``"foresight"`` (MapGo) or ``"none"``.
    :param n_correction_candidates: Gaussian candidates drawn by the correction (besides the original
        subgoal and the achieved one).
    :param critic_loss: ``"mse"`` (the paper's equation, SB3's TD3) or ``"huber"`` (the reference code).
    :param critic_weight_decay: Adam's (L2) weight decay on both levels' critics; the reference code uses 1e-4.
    :param target_update: When the target networks take their soft update: ``"actor"`` at each actor update (TD3,
        SB3), or ``"critic"`` after every critic update (the reference code: with the penalty's 5 critic updates
        per step, 5x the tracking per env step).
    :param adjacency_coef: lambda_adj of HRAC's adjacency constraint on the high-level actor; 0 disables the
        constraint (and the adjacency network, unless ``landmark_loss="higl"`` needs it).
    :param adjacency_factor: Achieved goals less than ``int(subgoal_freq * adjacency_factor)`` steps apart
        count as adjacent (the reference code's exclusive range).
    :param adjacency_margins: (positive, negative) margins of the contrastive loss; zeta_c is their mean.
    :param adjacency_train_freq: Refit the adjacency network each time this many new achieved goals came in.
    :param adjacency_epochs: Epochs per refit.
    :param adjacency_batch_size: Minibatch size of a refit.
    :param adjacency_pairs_per_epoch: Cell pairs sampled per epoch (see ``AdjacencyMemory.sample_pairs``).
    :param adjacency_learning_rate: Adam learning rate of the adjacency network.
    :param landmark_loss: Landmark guidance of the high-level actor: ``"aclg"``, ``"higl"`` or ``None``.
    :param landmark_coef: Weight of the landmark term (ACLG's lambda_landmark, HIGL's lambda_ld).
    :param n_coverage_landmarks: Landmarks chosen by farthest-point sampling.
    :param n_novelty_landmarks: Landmarks taken from the RND novelty queue.
    :param landmark_start_step: First env step at which the landmark graph is built.
    :param landmark_refresh_freq: Env steps between landmark refreshes (the reference: every high-level update).
    :param landmark_shift: delta_pseudo, the step from ag toward the landmark that gives the pseudo-landmark.
    :param landmark_clip_value: Graph edges with a low-level value below this are pruned.
    :param landmark_goal_threshold: The final goal itself is the landmark when its value exceeds this.
    :param landmark_initial_samples: Low-level transitions sampled for farthest-point sampling.
    :param landmark_batch_size: High-level samples per update on which the landmark term is computed;
        ``None`` uses the whole batch (the reference). Planning costs about 2 x n_landmarks low-level value
        evaluations per sample, the largest cost of an ACLG step on a CPU, so a smaller sub-batch trades
        variance of that term for speed.
    :param novelty_close_threshold: Novel states within this goal distance of a new episode are dropped.
    :param soft_relabel_shift: GCMR's delta_sg: relabeled subgoals move this far toward the correction's
        choice (see ``sb3_hrl.relabel.soft_relabel``); 0 replaces them outright.
    :param soft_relabel_norm: ``"sample"`` (the paper: each subgoal moves ``soft_relabel_shift``, stopping at
        its target) or ``"batch"`` (the reference code: the batch's shifts together have that norm).
    :param model_correction_rho: rho of ``correction="model"``: after j model steps the rollout state is
        (1 - rho^j) x model + rho^j x stored state.
    :param gradient_penalty_coef: GCMR's lambda_gp on the low-level critics' action-gradient penalty; 0 disables it.
    :param gradient_penalty_freq: The penalty is added on every this many low-level critic updates.
    :param gradient_penalty_probes: Probe actions per critic-batch state (128 x 16 = the reference's 2048).
    :param gradient_penalty_bound_scale: Factor on the bound sqrt(N) / (1 - gamma) x L_r; the reference code
        divides by its 2048 probes (1 / 2048), which turns the penalty into a plain slope penalty.
    :param gradient_penalty_probe_scale: Probe actions are drawn from U[-scale, scale] of the normalised action
        box; the reference's U[-1, 1] in raw units is 1/30 of the ant's +-30 torque range.
    :param critic_updates_per_step: Low-level critic updates per gradient step while the penalty is active
        (each on a fresh batch), as WGAN-GP does against the penalty's drag.
    :param rollout_planning_coef: GCMR's lambda_osrp on the low-level actor's one-step rollout planning term;
        0 disables it.
    :param rollout_planning_freq: The planning term is added on every this many low-level actor updates.
    :param rollout_planning_goals: Final goals of the high-level batch paired with each of its states by the planning
        term (the paper's 10).
    :param rollout_planning_subgoals: Subgoals drawn around pi_hi for each (state, goal) pair (the paper's 10): a
        state's rows are goals x subgoals, 12,800 for a batch of 128 at the defaults.
    :param dynamics_kwargs: Settings of the dynamics ensemble (the arguments of ``sb3_hrl.DynamicsEnsemble``):
        ``n_members`` (5), ``hidden_size`` (256), ``learning_rate`` (5e-3), ``batch_size`` (512), ``max_epochs``
        (50), ``max_updates`` (1000 Adam steps per round; ``None``: unbounded, the reference), ``holdout_fraction``
        (0.2), ``eval_every`` (1), ``patience`` (5), ``stop_metric`` (``"nll"``; the reference's
        ``"weighted_mse"``), ``weight_decay`` (5e-4), ``normalize_targets`` (True), ``sample_noise``
        (``"gaussian"``; the reference's ``"uniform"``), ``nll_beta`` (0.5, beta-NLL; the reference's plain NLL: 0),
        ``max_logvar`` (2.0; the reference's 0.5), ``min_logvar`` (-10); and of its data: ``target`` (``"one_step"``: (s_t, a_t)
        -> s_(t+1) - s_t from the low-level buffer; ``"segment"``: the reference code's (s_t, a_t) -> s_(t+c) -
        s_t from the high-level buffer, first action only), ``recent_samples`` (10,000) and ``max_samples``
        (50,000): past ``max_samples`` rows, a round uses the latest ``recent_samples`` plus ``max_samples`` drawn
        at random. Rows are held out by buffer slot, the same slots in every round.
    :param dynamics_start_step: First env step at which the dynamics model is trained.
    :param dynamics_train_freq: Env steps between training rounds of the dynamics model.
    :param gcmr_start_step: The penalty and the planning term switch on from this env step, once the model
        has been trained (``correction="model"`` uses the model as soon as it is trained).
    :param gcmr_precision: ``"auto"``, ``"float32"`` or ``"bfloat16"``: the precision of GCMR's large extra
        computations (the relabeling's candidate evaluation, model rollouts or HIRO's low-actor log-likelihoods,
        the gradient penalty and the planning term), run under torch autocast in bf16: 2-3x faster where the
        device multiplies bf16 natively, at bf16's ~3 significant digits in those terms, and several times
        slower where it does not. ``"auto"`` picks bf16 only where it is native (see ``sb3_hrl.precision``) and
        is resolved again on the machine that loads a zip; an explicit ``"bfloat16"`` elsewhere warns. The TD
        losses and the optimiser steps stay in float32.
    :param landmark_precision: ``"auto"``, ``"float32"`` or ``"bfloat16"`` (as ``gcmr_precision``) for the
        landmark graph's low-level values (its rebuild and the per-sample planning, the largest cost of an ACLG
        step): about 2.5x faster in native bf16, at ~3 significant digits in the edge values, so near-tied
        landmarks may be chosen differently. The values are returned, pruned and closed in float32.
    :param on_non_finite: What a NaN or inf loss does: ``"raise"`` stops training with a FloatingPointError
        naming the loss (the weights stay those of the previous step); ``"skip"`` skips that update (a relabeling
        whose model rollout diverged keeps the stored subgoals) and counts it in ``train/skipped_updates``.
    :param stats_window_size: Episodes averaged in the ``rollout/`` logs (SB3).
    :param tensorboard_log: Folder of the TensorBoard logs, or None (SB3).
    :param policy_kwargs: Arguments of the policy (see ``HierarchicalPolicy``), e.g. ``dict(net_arch=[300, 300])``.
    :param verbose: 0 silent, 1 training information, 2 debug (SB3).
    :param seed: Seed of torch, numpy, the env and the algorithm's own generator.
    :param device: Torch device, ``"auto"`` for CUDA where available.
    :param _init_setup_model: Build the networks at construction (SB3; ``load`` builds them itself).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MultiInputPolicy": HierarchicalPolicy}
    policy: HierarchicalPolicy
    replay_buffer: HierarchicalReplayBuffer  # type: ignore[assignment]

    @accepts_method
    @accepts_integral_floats()
    def __init__(
        self,
        policy: str | type[HierarchicalPolicy],
        env: GymEnv | str,
        method: str | None = None,
        learning_rate: float | Schedule = 1e-3,
        actor_learning_rate: float = 1e-4,
        buffer_size: int = 200_000,
        high_buffer_size: int = 200_000,
        learning_starts: int = 500,
        batch_size: int = 128,
        high_batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.95,
        high_gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        high_train_freq: int = 10,
        policy_delay: int = 1,
        high_policy_delay: int = 1,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        high_target_policy_noise: float = 0.2,
        high_target_noise_clip: float = 0.5,
        subgoal_freq: int = 10,
        relative_subgoals: bool = True,
        subgoal_range: float | list[float] | None = None,
        subgoal_centre: list[float] | None = None,
        high_reward_scale: float = 0.1,
        low_reward_scale: float = 1.0,
        high_noise_sigma: float = 1.0,
        low_noise_sigma: float = 1.0,
        correction: str = "hiro",
        n_correction_candidates: int = 10,
        critic_loss: str = "mse",
        critic_weight_decay: float = 0.0,
        target_update: str = "actor",
        adjacency_coef: float = 0.0,
        adjacency_factor: float = 0.5,
        adjacency_margins: tuple[float, float] = (1.0, 1.2),
        adjacency_train_freq: int = 50_000,
        adjacency_epochs: int = 25,
        adjacency_batch_size: int = 64,
        adjacency_pairs_per_epoch: int = 8192,
        adjacency_learning_rate: float = 2e-4,
        landmark_loss: str | None = None,
        landmark_coef: float = 1.0,
        n_coverage_landmarks: int = 60,
        n_novelty_landmarks: int = 60,
        landmark_start_step: int = 60_000,
        landmark_refresh_freq: int = 10,
        landmark_shift: float = 2.0,
        landmark_clip_value: float = -38.0,
        landmark_goal_threshold: float = -10.0,
        landmark_initial_samples: int = 1000,
        landmark_batch_size: int | None = None,
        novelty_close_threshold: float = 0.2,
        soft_relabel_shift: float = 0.0,
        soft_relabel_norm: str = "sample",
        model_correction_rho: float = 0.95,
        gradient_penalty_coef: float = 0.0,
        gradient_penalty_freq: int = 5,
        gradient_penalty_probes: int = 16,
        gradient_penalty_bound_scale: float = 1.0,
        gradient_penalty_probe_scale: float = 1.0,
        critic_updates_per_step: int = 5,
        rollout_planning_coef: float = 0.0,
        rollout_planning_freq: int = 10,
        rollout_planning_goals: int = 10,
        rollout_planning_subgoals: int = 10,
        dynamics_kwargs: dict[str, Any] | None = None,
        dynamics_start_step: int = 20_000,
        dynamics_train_freq: int = 2000,
        gcmr_start_step: int = 20_000,
        on_non_finite: str = "raise",
        gcmr_precision: str = "auto",
        landmark_precision: str = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if isinstance(env, str):
            env = make_env(env, seed=seed)  # with its task's wrappers, as the zoo builds it
        missing = [] if env is None else missing_wrappers(env)
        if missing:
            warnings.warn(
                f"The env lacks {missing}, which the zoo and sb3_hrl.make_env add for its task: rollout/success_rate "
                "or the observation then differ from the zoo's runs. Pass the env id, or sb3_hrl.make_env(env_id), "
                "to train what the zoo trains.",
                stacklevel=4,  # the caller of the constructor's two decorators
            )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.actor_learning_rate = actor_learning_rate
        self.high_buffer_size = high_buffer_size
        self.high_batch_size = high_batch_size
        self.high_gamma = high_gamma
        self.high_train_freq = high_train_freq
        self.high_policy_delay = high_policy_delay
        self.high_target_policy_noise = high_target_policy_noise
        self.high_target_noise_clip = high_target_noise_clip
        self.subgoal_freq = subgoal_freq
        self.relative_subgoals = relative_subgoals
        self.method = method
        self.subgoal_range = subgoal_range
        self.subgoal_centre = subgoal_centre
        self.high_reward_scale = high_reward_scale
        self.low_reward_scale = low_reward_scale
        self.high_noise_sigma = high_noise_sigma
        self.low_noise_sigma = low_noise_sigma
        self.correction = correction
        self.n_correction_candidates = n_correction_candidates
        self.critic_loss = critic_loss
        self.critic_weight_decay = critic_weight_decay
        self.target_update = target_update
        self.adjacency_coef = adjacency_coef
        self.adjacency_factor = adjacency_factor
        self.adjacency_margins = tuple(adjacency_margins)
        self.adjacency_train_freq = adjacency_train_freq
        self.adjacency_epochs = adjacency_epochs
        self.adjacency_batch_size = adjacency_batch_size
        self.adjacency_pairs_per_epoch = adjacency_pairs_per_epoch
        self.adjacency_learning_rate = adjacency_learning_rate
        self.landmark_loss = landmark_loss
        self.landmark_coef = landmark_coef
        self.n_coverage_landmarks = n_coverage_landmarks
        self.n_novelty_landmarks = n_novelty_landmarks
        self.landmark_start_step = landmark_start_step
        self.landmark_refresh_freq = landmark_refresh_freq
        self.landmark_shift = landmark_shift
        self.landmark_clip_value = landmark_clip_value
        self.landmark_goal_threshold = landmark_goal_threshold
        self.landmark_initial_samples = landmark_initial_samples
        self.landmark_batch_size = landmark_batch_size
        self.novelty_close_threshold = novelty_close_threshold
        self.soft_relabel_shift = soft_relabel_shift
        self.soft_relabel_norm = soft_relabel_norm
        self.model_correction_rho = model_correction_rho
        self.gradient_penalty_coef = gradient_penalty_coef
        self.gradient_penalty_freq = gradient_penalty_freq
        self.gradient_penalty_probes = gradient_penalty_probes
        self.gradient_penalty_bound_scale = gradient_penalty_bound_scale
        self.gradient_penalty_probe_scale = gradient_penalty_probe_scale
        self.critic_updates_per_step = critic_updates_per_step
        self.rollout_planning_coef = rollout_planning_coef
        self.rollout_planning_freq = rollout_planning_freq
        self.rollout_planning_goals = rollout_planning_goals
        self.rollout_planning_subgoals = rollout_planning_subgoals
        if dynamics_kwargs is not None and not isinstance(dynamics_kwargs, dict):
            raise ValueError(
                f"dynamics_kwargs must be a dict, got {type(dynamics_kwargs).__name__} {dynamics_kwargs!r} (in a zoo "
                "YAML file write it as a mapping, e.g. 'dynamics_kwargs: {hidden_size: 256}', not as a string)."
            )
        self.dynamics_kwargs = integral_arguments(DYNAMICS_INTEGER_KWARGS, dict(dynamics_kwargs or {}), "dynamics_kwargs[{!r}]")
        # Saved with the model: a later release can tell which defaults a zip was trained with.
        self.sb3_hrl_version = __version__
        self.dynamics_start_step = dynamics_start_step
        self.dynamics_train_freq = dynamics_train_freq
        self.gcmr_start_step = gcmr_start_step
        self.on_non_finite = on_non_finite
        self.gcmr_precision = gcmr_precision
        self.landmark_precision = landmark_precision
        self._n_skipped_updates = 0
        self._n_high_updates = 0
        self._n_low_critic_updates = 0
        self._n_low_actor_updates = 0
        # Learned state that is pickled with the model (kept by _setup_model when a zip is loaded).
        self.adjacency_memory: AdjacencyMemory | None = None
        self.novelty_queue: NoveltyQueue | None = None
        self.landmark_graph: LandmarkGraph | None = None
        self.last_landmark_refresh: int | None = None
        self.last_dynamics_fit: int | None = None
        self.dynamics_history: list[dict[str, float]] = []
        if _init_setup_model:
            self._setup_model()

    def _check_config(self) -> None:
        if self.correction not in CORRECTIONS:
            raise ValueError(f"Unknown correction={self.correction!r}: use one of {tuple(CORRECTIONS)}.")
        if self.on_non_finite not in ("raise", "skip"):
            raise ValueError(f"Unknown on_non_finite={self.on_non_finite!r}: use 'raise' or 'skip'.")
        if self.soft_relabel_norm not in SOFT_RELABEL_NORMS:
            raise ValueError(f"Unknown soft_relabel_norm={self.soft_relabel_norm!r}: use one of {SOFT_RELABEL_NORMS}.")
        if self.soft_relabel_shift > 0 and self.correction == "none":
            raise ValueError("soft_relabel_shift > 0 softens a relabeling, but correction='none' relabels nothing: set a correction.")
        if not 0.0 <= self.model_correction_rho <= 1.0:
            raise ValueError(f"model_correction_rho must be in [0, 1], got {self.model_correction_rho}.")
        unknown = set(self.dynamics_kwargs) - set(DYNAMICS_MODEL_KWARGS) - set(DYNAMICS_DATA_DEFAULTS)
        if unknown:
            raise ValueError(
                f"Unknown dynamics_kwargs {sorted(unknown)}: use {sorted(DYNAMICS_MODEL_KWARGS + tuple(DYNAMICS_DATA_DEFAULTS))}."
            )
        if self._dynamics_data["target"] not in DYNAMICS_TARGETS:
            raise ValueError(f"Unknown dynamics_kwargs['target']={self._dynamics_data['target']!r}: use one of {DYNAMICS_TARGETS}.")
        if self.critic_loss not in CRITIC_LOSSES:
            raise ValueError(f"Unknown critic_loss={self.critic_loss!r}: use one of {tuple(CRITIC_LOSSES)}.")
        if self.target_update not in TARGET_UPDATES:
            raise ValueError(f"Unknown target_update={self.target_update!r}: use one of {TARGET_UPDATES}.")
        for name in (
            "subgoal_freq",
            "high_train_freq",
            "policy_delay",
            "high_policy_delay",
            "batch_size",
            "high_batch_size",
            "gradient_penalty_freq",
            "gradient_penalty_probes",
            "critic_updates_per_step",
            "rollout_planning_freq",
            "rollout_planning_goals",
            "rollout_planning_subgoals",
            "dynamics_train_freq",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}.")
        for name in (
            "high_noise_sigma",
            "low_noise_sigma",
            "n_correction_candidates",
            "high_reward_scale",
            "low_reward_scale",
            "adjacency_coef",
            "landmark_coef",
            "landmark_shift",
            "n_coverage_landmarks",
            "n_novelty_landmarks",
            "soft_relabel_shift",
            "gradient_penalty_coef",
            "gradient_penalty_bound_scale",
            "gradient_penalty_probe_scale",
            "critic_weight_decay",
            "rollout_planning_coef",
            "dynamics_start_step",
            "gcmr_start_step",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}.")
        if self.landmark_loss is not None and self.landmark_loss not in LANDMARK_LOSSES:
            raise ValueError(f"Unknown landmark_loss={self.landmark_loss!r}: use one of {LANDMARK_LOSSES} or None.")
        if self.uses_adjacency and int(self.subgoal_freq * self.adjacency_factor) < 2:
            raise ValueError(
                f"adjacency_factor={self.adjacency_factor} with subgoal_freq={self.subgoal_freq} marks no pair adjacent: "
                "int(subgoal_freq * adjacency_factor) must be >= 2."
            )
        if self.landmark_loss is not None:
            if self.n_coverage_landmarks + self.n_novelty_landmarks < 1:
                raise ValueError("landmark_loss is set but n_coverage_landmarks + n_novelty_landmarks is 0.")
            if self.n_coverage_landmarks > self.landmark_initial_samples:
                raise ValueError(
                    f"n_coverage_landmarks={self.n_coverage_landmarks} exceeds the landmark_initial_samples="
                    f"{self.landmark_initial_samples} transitions they are chosen from."
                )
            if self.landmark_refresh_freq < 1:
                raise ValueError(f"landmark_refresh_freq must be >= 1, got {self.landmark_refresh_freq}.")
            if self.landmark_batch_size is not None and self.landmark_batch_size < 1:
                raise ValueError(f"landmark_batch_size must be >= 1 or None, got {self.landmark_batch_size}.")
        if self._vec_normalize_env is not None:
            raise ValueError(
                "HierarchicalTD3 does not support VecNormalize: subgoals and the intrinsic reward live in raw "
                "goal units. Remove the normalization (zoo: normalize: False)."
            )

    def _setup_model(self) -> None:
        check_goal_env_spaces(self.observation_space, self.action_space)
        self._check_config()
        self._setup_lr_schedule()
        self._convert_train_freq()
        self.precisions = resolve_precisions(
            {"gcmr_precision": self.gcmr_precision, "landmark_precision": self.landmark_precision}, self.device
        )
        self.set_random_seed(self.seed)
        self._generator = th.Generator(device="cpu")
        if self.seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(self.seed)
        self.subgoal_scheme = SubgoalScheme.from_goal_space(
            self.observation_space["achieved_goal"], self.subgoal_range, self.relative_subgoals, self.subgoal_centre
        )
        self.policy = self.policy_class(
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            subgoal_scheme=self.subgoal_scheme,
            subgoal_freq=self.subgoal_freq,
            actor_learning_rate=self.actor_learning_rate,
            critic_weight_decay=self.critic_weight_decay,
            **self.policy_kwargs,
        ).to(self.device)
        self._dims = (
            self.observation_space["observation"].shape[0],
            self.subgoal_scheme.dim,
            self.action_space.shape[0],
        )
        self.replay_buffer = HierarchicalReplayBuffer(
            self.buffer_size, self.high_buffer_size, self.subgoal_freq, *self._dims, device=self.device
        )
        action_half_range = (self.action_space.high - self.action_space.low) / 2
        self._low_noise_unit = th.as_tensor(self.low_noise_sigma / action_half_range, dtype=th.float32, device=self.device)
        self._setup_guidance()
        self._setup_dynamics()

    @property
    def _dynamics_data(self) -> dict[str, Any]:
        return {**DYNAMICS_DATA_DEFAULTS, **{k: v for k, v in self.dynamics_kwargs.items() if k in DYNAMICS_DATA_DEFAULTS}}

    @property
    def uses_dynamics(self) -> bool:
        """Whether a GCMR component (or the foresight correction) needs the dynamics model."""
        return "dynamics" in auxiliary_networks(vars(self))

    def _autocast(self, setting: str) -> th.autocast:
        """Torch autocast at the precision ``setting`` resolved to on this model's device (see ``precisions``)."""
        dtype = PRECISIONS[self.precisions[setting]]
        return th.autocast(self.device.type, dtype=dtype or th.float32, enabled=dtype is not None)

    def _gcmr_autocast(self) -> th.autocast:
        """The precision of GCMR's large extra computations (``gcmr_precision``)."""
        return self._autocast("gcmr_precision")

    @property
    def gcmr_active(self) -> bool:
        """Whether the penalty and the planning term apply now: past ``gcmr_start_step`` with a trained model."""
        return self.uses_dynamics and self.num_timesteps >= self.gcmr_start_step and self.dynamics.is_trained

    def _setup_dynamics(self) -> None:
        """The ensemble over the model state [observation, achieved_goal] (weights and scaler come from a zip on load)."""
        if not self.uses_dynamics:
            return
        obs_dim, goal_dim, action_dim = self._dims
        model_kwargs = {k: v for k, v in self.dynamics_kwargs.items() if k in DYNAMICS_MODEL_KWARGS}
        self.dynamics = DynamicsEnsemble(obs_dim + goal_dim, action_dim, **model_kwargs).to(self.device)

    @property
    def uses_adjacency(self) -> bool:
        """Whether the adjacency network is trained: HRAC's constraint or HIGL's landmark hinge needs it."""
        return "adjacency_network" in auxiliary_networks(vars(self))

    def _setup_guidance(self) -> None:
        """Networks (weights come from the zip on load) and, unless loaded, the memories of HRAC/HIGL/ACLG."""
        obs_dim, goal_dim, _ = self._dims
        if self.uses_adjacency:
            self.adjacency_network = AdjacencyNetwork(goal_dim).to(self.device).requires_grad_(False)
            self.adjacency_optimizer = th.optim.Adam(self.adjacency_network.parameters(), lr=self.adjacency_learning_rate)
            if self.adjacency_memory is None:
                window = int(self.subgoal_freq * self.adjacency_factor) - 1
                self.adjacency_memory = AdjacencyMemory(window, n_envs=1, goal_dim=goal_dim)
        if self.landmark_loss is not None:
            self.rnd = RandomNetworkDistillation(obs_dim).to(self.device)
            if self.novelty_queue is None:
                self.novelty_queue = NoveltyQueue(self.n_novelty_landmarks, obs_dim, goal_dim, self.novelty_close_threshold)
            if self.landmark_graph is None:
                self.landmark_graph = LandmarkGraph()
            self.novelty_queue.to(self.device)

    @property
    def adjacency_zeta(self) -> float:
        """zeta_c, the embedding distance that counts as c-step adjacent: the mean of the two margins."""
        return sum(self.adjacency_margins) / 2

    # ---------------------------------------------------------------- collection
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        env_was_reset = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        n_envs = self.env.num_envs
        recorder = getattr(self, "_recorder", None)
        if env_was_reset or recorder is None or len(recorder.length) != n_envs:
            # Every env opens a new segment at its next step. A learn() that continues the previous one keeps
            # the segments in progress; a loaded model cannot (its half-recorded segments were not saved).
            self._recorder = SegmentRecorder(n_envs, self.subgoal_freq, *self._dims)
            self._subgoal = np.zeros((n_envs, self.subgoal_scheme.dim), dtype=np.float32)
            self._segment_steps = np.full(n_envs, self.subgoal_freq, dtype=np.int64)
            if self.adjacency_memory is not None:
                self.adjacency_memory.restart_trajectories(n_envs)
            self._subgoal_distances: deque[float] = deque(maxlen=self._stats_window_size * 100)
        self._warn_late_starts()
        self.logger.log(f"HierarchicalTD3 precisions on {self.device}: {self.precisions}")
        return result

    def _warn_late_starts(self) -> None:
        """A feature whose start step lies past the end of this run would silently never train: say so."""
        starts = {}
        if self.landmark_loss is not None:
            starts["landmark_start_step"] = self.landmark_start_step
        if self.uses_dynamics:
            starts["dynamics_start_step"] = self.dynamics_start_step
        if self.gradient_penalty_coef > 0 or self.rollout_planning_coef > 0:
            starts["gcmr_start_step"] = max(self.gcmr_start_step, self.dynamics_start_step)
        for name, step in starts.items():
            if step > self._total_timesteps:
                warnings.warn(
                    f"{name}={step} lies after the end of this run ({self._total_timesteps} steps): the feature it "
                    f"starts will not be used. Lower {name} or train longer.",
                    stacklevel=5,  # the user's learn() call
                )

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """Add the landmark and dynamics schedules of the features that are on, unless the user passed them.

        They run before the user's callbacks, so a checkpoint saved at a step already holds that step's graph
        refresh and model round, and a run resumed from it keeps the schedule of an unbroken one."""
        needed = []
        if self.landmark_loss is not None and not _contains_callback(callback, LandmarkGraphCallback):
            needed.append(LandmarkGraphCallback())
        if self.uses_dynamics and not _contains_callback(callback, DynamicsTrainingCallback):
            needed.append(DynamicsTrainingCallback())
        if needed:
            given = [] if callback is None else list(callback) if isinstance(callback, list) else [callback]
            callback = [*needed, *given]
        return super()._init_callback(callback, progress_bar)

    def _randn(self, *shape: int) -> th.Tensor:
        return th.randn(shape, generator=self._generator).to(self.device)

    def _rand_unit(self, *shape: int) -> th.Tensor:
        return (2 * th.rand(shape, generator=self._generator) - 1).to(self.device)

    @property
    def current_subgoal(self) -> np.ndarray:
        """The subgoal each training env is following now, goal units [n_envs, goal_dim]."""
        return self._subgoal.copy()

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Subgoals where a segment starts (with exploration noise), then the noisy low-level action."""
        obs_np = self._last_obs
        obs, _ = self.policy.float_obs(obs_np)
        warmup = self.num_timesteps < learning_starts
        decide = self._segment_steps >= self.subgoal_freq
        scheme = self.subgoal_scheme
        with th.no_grad():
            if decide.any():
                if warmup:
                    proposal = scheme.from_unit(self._rand_unit(n_envs, scheme.dim))
                else:
                    proposal = self.policy.propose_subgoal(obs) + self.high_noise_sigma * self._randn(n_envs, scheme.dim)
                self._subgoal[decide] = scheme.clip(proposal).cpu().numpy()[decide]
                envs = np.flatnonzero(decide)
                self._recorder.start(envs, obs_np, self._subgoal)
                self._segment_steps[envs] = 0
            if warmup:
                scaled = self._rand_unit(n_envs, self._dims[2])
            else:
                subgoal = th.as_tensor(self._subgoal, device=self.device)
                scaled = self.policy.act(obs, subgoal) + self._low_noise_unit * self._randn(n_envs, self._dims[2])
            buffer_action = scaled.clamp(-1.0, 1.0).cpu().numpy()
        return self.policy.unscale_action(buffer_action), buffer_action

    def _store_transition(
        self,
        replay_buffer: HierarchicalReplayBuffer,  # type: ignore[override]
        buffer_action: np.ndarray,
        new_obs: dict[str, np.ndarray],  # type: ignore[override]
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Write the low-level step, advance each env's segment and close finished segments."""
        last = self._last_obs
        next_obs = {key: value.copy() for key, value in new_obs.items()}
        for key, value in {**next_obs, "reward": reward}.items():
            if not np.all(np.isfinite(value)):
                envs = np.flatnonzero(~np.isfinite(value).reshape(len(value), -1).all(axis=1)).tolist()
                raise FloatingPointError(
                    f"The env returned a non-finite '{key}' (envs {envs}) at step {self.num_timesteps}; nothing "
                    "was stored. Fix the env (or wrap it to clip or reset such values)."
                )
        for i in np.flatnonzero(dones):
            terminal_obs = infos[i].get("terminal_observation")
            if terminal_obs is not None:
                for key in next_obs:
                    next_obs[key][i] = terminal_obs[key]
        timeouts = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
        terminal = dones & ~timeouts
        replay_buffer.low.add(
            observation=last["observation"],
            achieved_goal=last["achieved_goal"],
            subgoal=self._subgoal,
            action=buffer_action,
            next_observation=next_obs["observation"],
            next_achieved_goal=next_obs["achieved_goal"],
            terminal=terminal,
        )
        self._recorder.step(buffer_action, reward, next_obs)
        if self.adjacency_memory is not None:
            self.adjacency_memory.observe(last["achieved_goal"], next_obs["achieved_goal"], dones)
        self._segment_steps += 1
        closed = self._recorder.finished(dones)
        if closed.size:
            replay_buffer.high.add(**self._recorder.emit(closed, terminal[closed], self.high_reward_scale))
        self._subgoal = self.subgoal_scheme.transition(self._subgoal, last["achieved_goal"], next_obs["achieved_goal"]).astype(np.float32)
        remaining = self.subgoal_scheme.low_level_goal(self._subgoal, next_obs["achieved_goal"])
        self._subgoal_distances.extend(np.linalg.norm(remaining, axis=-1).tolist())
        self._segment_steps[dones] = self.subgoal_freq
        self._last_obs = new_obs
        self._last_original_obs = new_obs

    # ---------------------------------------------------------------- training
    def _td3_target(
        self,
        level: LevelNetworks,
        next_inputs: th.Tensor,
        reward: th.Tensor,
        terminal: th.Tensor,
        gamma: float,
        noise_std: float,
        noise_clip: float,
    ) -> th.Tensor:
        """Clipped double-Q target with target policy smoothing."""
        with th.no_grad():
            next_action = level.actor_target(next_inputs)
            noise = (noise_std * self._randn(*next_action.shape)).clamp(-noise_clip, noise_clip)
            next_action = (next_action + noise).clamp(-1.0, 1.0)
            next_q = th.min(th.cat(level.critic_target(next_inputs, next_action), dim=1), dim=1).values
            return reward + (1.0 - terminal) * gamma * next_q

    def _checked(self, name: str, loss: th.Tensor) -> float:
        """The loss as a float. A NaN or inf never reaches the weights: it stops training
        (``on_non_finite="raise"``) or the caller skips the update (``"skip"``, counted in ``train/skipped_updates``)."""
        value = float(loss.item())
        if not np.isfinite(value):
            if self.on_non_finite == "raise":
                raise FloatingPointError(
                    f"{name} is {value} at step {self.num_timesteps}; training stopped before the update, so the "
                    "weights are those of the previous step. Check the env's observations and rewards, or lower the "
                    "learning rates (on_non_finite='skip' skips such updates instead)."
                )
            self._n_skipped_updates += 1
        return value

    def _critic_step(
        self, level: LevelNetworks, inputs: th.Tensor, actions: th.Tensor, target: th.Tensor, name: str, extra: th.Tensor | None = None
    ) -> float:
        """One critic step on the TD loss (plus ``extra``, e.g. the gradient penalty); returns the TD loss."""
        loss_fn = CRITIC_LOSSES[self.critic_loss]
        td_loss = sum(loss_fn(q.squeeze(1), target) for q in level.critic(inputs, actions))
        value = self._checked(name, td_loss)
        loss = td_loss if extra is None else td_loss + extra
        if not np.isfinite(value) or (extra is not None and not np.isfinite(self._checked(f"{name} with its penalty", loss))):
            return value
        level.critic_optimizer.zero_grad()
        loss.backward()
        level.critic_optimizer.step()
        if self.target_update == "critic":
            self._update_targets(level)
        return value

    def _update_targets(self, level: LevelNetworks) -> None:
        """Soft update of the level's target critic and target actor."""
        polyak_update(level.critic.parameters(), level.critic_target.parameters(), self.tau)
        polyak_update(level.actor.parameters(), level.actor_target.parameters(), self.tau)

    def _apply_actor_loss(
        self,
        level: LevelNetworks,
        loss: th.Tensor,
        name: str,
        extra_gradient: Callable[[list[th.Tensor]], bool] | None = None,
    ) -> float:
        """One actor step on ``loss`` (plus the gradient ``extra_gradient`` accumulates, if given; it returns
        False to skip the step), then the soft target updates of the level.

        Gradients are accumulated into the actor's weights only: the other networks a loss passes through
        (critics, the other level, the dynamics model) are judges here, not learners.
        """
        value = self._checked(name, loss)
        if not np.isfinite(value):
            return value
        params = list(level.actor.parameters())
        level.actor_optimizer.zero_grad()
        if extra_gradient is not None and not extra_gradient(params):
            level.actor_optimizer.zero_grad()
            return value
        loss.backward(inputs=params)
        level.actor_optimizer.step()
        if self.target_update == "actor":
            self._update_targets(level)
        return value

    def _low_inputs(self, batch: StepBatch) -> th.Tensor:
        return self.policy.low_input(batch.observation, self.subgoal_scheme.low_level_goal(batch.subgoal, batch.achieved_goal))

    def _low_targets(self, batch: StepBatch) -> tuple[th.Tensor, th.Tensor]:
        """Intrinsic rewards and TD targets of a low-level batch."""
        scheme, low = self.subgoal_scheme, self.policy.low
        reward = self.low_reward_scale * scheme.intrinsic_reward(batch.subgoal, batch.achieved_goal, batch.next_achieved_goal)
        next_subgoal = scheme.transition(batch.subgoal, batch.achieved_goal, batch.next_achieved_goal)
        next_inputs = self.policy.low_input(batch.next_observation, scheme.low_level_goal(next_subgoal, batch.next_achieved_goal))
        target = self._td3_target(low, next_inputs, reward, batch.terminal, self.gamma, self.target_policy_noise, self.target_noise_clip)
        return reward, target

    @property
    def gcmr_schedule(self) -> gcmr.GCMRSchedule:
        """When GCMR's penalty and planning term act (read from the current arguments)."""
        return gcmr.GCMRSchedule(
            self.gradient_penalty_coef,
            self.gradient_penalty_freq,
            self.critic_updates_per_step,
            self.rollout_planning_coef,
            self.rollout_planning_freq,
        )

    def _low_critic_update(self, batch: StepBatch, target: th.Tensor, stats: dict[str, list[float]]) -> None:
        """TD update of the low-level twin critic, with GCMR's gradient penalty when it is due."""
        inputs = self._low_inputs(batch)
        penalty = None
        self._n_low_critic_updates += 1
        if self.gcmr_schedule.penalty_due(self._n_low_critic_updates, self.gcmr_active):
            penalty = self.gradient_penalty_coef * self._gradient_penalty(batch, inputs, stats)
        stats.setdefault("low_critic_loss", []).append(self._critic_step(self.policy.low, inputs, batch.action, target, "low_critic_loss", penalty))

    def _gradient_penalty(self, batch: StepBatch, inputs: th.Tensor, stats: dict[str, list[float]]) -> th.Tensor:
        """GCMR's penalty on this critic batch (see ``sb3_hrl.gcmr.penalty``), at ``gcmr_precision``."""
        with self._gcmr_autocast():
            penalty, lipschitz = gcmr.penalty(
                self.policy.low.critic,
                self.dynamics,
                self.subgoal_scheme,
                batch,
                inputs,
                self._generator,
                probes=self.gradient_penalty_probes,
                probe_scale=self.gradient_penalty_probe_scale,
                bound_scale=self.gradient_penalty_bound_scale,
                gamma=self.gamma,
                reward_scale=self.low_reward_scale,
            )
        # Recorded only: the critic step checks the loss with the penalty before it applies it (one skip, one count).
        stats.setdefault("gradient_penalty", []).append(penalty.item())
        stats.setdefault("reward_lipschitz_bound", []).append(float(lipschitz))
        return penalty

    def _low_actor_update(self, batch: StepBatch, stats: dict[str, list[float]]) -> None:
        """-Q1 of the low level, plus GCMR's rollout planning term when it is due."""
        low = self.policy.low
        inputs = self._low_inputs(batch)
        loss = -low.critic.q1(inputs, low.actor(inputs)).mean()
        self._n_low_actor_updates += 1
        planning = None
        if self.gcmr_schedule.planning_due(self._n_low_actor_updates, self.gcmr_active) and len(self.replay_buffer.high) > 0:
            planning = functools.partial(self._rollout_planning_gradient, stats=stats)
        stats.setdefault("low_actor_loss", []).append(self._apply_actor_loss(low, loss, "low_actor_loss", planning))

    def _rollout_planning_gradient(self, params: list[th.Tensor], stats: dict[str, list[float]]) -> bool:
        """Accumulate lambda_osrp x OSRP's gradient on a high-level batch (see ``sb3_hrl.gcmr.planning_gradient``);
        False if the loss was not finite (skip mode)."""
        total = gcmr.planning_gradient(
            self.policy,
            self.dynamics,
            self.replay_buffer.high.sample(self.high_batch_size, self._generator),
            params,
            self._generator,
            coef=self.rollout_planning_coef,
            goals_per_state=self.rollout_planning_goals,
            subgoals_per_goal=self.rollout_planning_subgoals,
            target_noise=self.high_target_policy_noise,
            target_noise_clip=self.high_target_noise_clip,
            autocast=self._gcmr_autocast,
            check=self._checked,
        )
        if total is None:
            return False
        stats.setdefault("osrp_loss", []).append(total)
        return True

    def _train_low(self, batch_size: int, update_actor: bool, stats: dict[str, list[float]]) -> None:
        """One low-level gradient step: ``critic_updates_per_step`` critic updates while the penalty is on.

        With ``target_update="actor"`` the target networks only move at the actor update, so the TD targets of
        all the step's critic minibatches are computed in one batched pass (the same values as one pass per
        minibatch); with ``"critic"`` each minibatch's targets are computed after the previous update moved them.
        """
        n_critic = self.gcmr_schedule.critic_updates(self.gcmr_active)
        batch = self.replay_buffer.low.sample(n_critic * batch_size, self._generator)
        if self.target_update == "actor":
            reward, target = self._low_targets(batch)
            stats.setdefault("low_intrinsic_reward", []).append(float(reward.mean()))
            for minibatch, minibatch_target in zip(batch.chunks(n_critic), target.chunk(n_critic)):
                self._low_critic_update(minibatch, minibatch_target, stats)
        else:
            for minibatch in batch.chunks(n_critic):
                reward, target = self._low_targets(minibatch)
                stats.setdefault("low_intrinsic_reward", []).append(float(reward.mean()))
                self._low_critic_update(minibatch, target, stats)
        if update_actor:
            self._low_actor_update(minibatch, stats)

    def relabel_context(self) -> RelabelContext:
        """What the correction uses besides the batch: the scheme, the current low-level policy, the model."""
        return RelabelContext(
            self.subgoal_scheme,
            self.policy.low_action,
            self._generator,
            self.n_correction_candidates,
            getattr(self, "dynamics", None),
            self.model_correction_rho,
        )

    def _relabel(self, batch: SegmentBatch) -> tuple[th.Tensor, dict[str, float]]:
        """The subgoal to replay each segment with: the correction's choice, softened when configured."""
        if self.correction == "none":
            return batch.subgoal, {}
        context = self.relabel_context()
        with th.no_grad():
            try:
                with self._gcmr_autocast():
                    relabeled = CORRECTIONS[self.correction](batch, context).float()
            except FloatingPointError as error:
                if self.on_non_finite == "raise":
                    raise FloatingPointError(f"correction={self.correction!r} at step {self.num_timesteps}: {error}") from error
                self._n_skipped_updates += 1
                relabeled = batch.subgoal
            subgoal = soft_relabel(batch.subgoal, relabeled, self.soft_relabel_shift, self.subgoal_scheme, self.soft_relabel_norm)
        shift = th.linalg.vector_norm(subgoal - batch.subgoal, dim=-1)
        return subgoal, {"relabel_shift": float(shift.mean()), "correction_changed_fraction": float((shift > 1e-6).float().mean())}

    def _train_high(self, batch: SegmentBatch, update_actor: bool) -> dict[str, float]:
        high, policy = self.policy.high, self.policy
        subgoal, stats = self._relabel(batch)
        inputs = policy.high_input(batch.observation, batch.achieved_goal, batch.desired_goal)
        next_inputs = policy.high_input(batch.next_observation, batch.next_achieved_goal, batch.desired_goal)
        target = self._td3_target(
            high,
            next_inputs,
            batch.reward,
            batch.terminal,
            self.high_gamma,
            self.high_target_policy_noise,
            self.high_target_noise_clip,
        )
        stats["high_critic_loss"] = self._critic_step(high, inputs, self.subgoal_scheme.to_unit(subgoal), target, "high_critic_loss")
        stats["high_reward"] = float(batch.reward.mean())
        if update_actor:
            stats.update(self._high_actor_step(batch, inputs))
        return stats

    def low_level_value(self, observation: th.Tensor, achieved_goal: th.Tensor, target: th.Tensor) -> th.Tensor:
        """V_lo of reaching ``target`` from (observation, ag): min of the twin critics at the low policy's action."""
        low = self.policy.low
        inputs = self.policy.low_input(observation, target - achieved_goal)
        return th.min(th.cat(low.critic(inputs, low.actor(inputs)), dim=1), dim=1).values

    def landmark_value(self, observation: th.Tensor, achieved_goal: th.Tensor, target: th.Tensor) -> th.Tensor:
        """:meth:`low_level_value` at ``landmark_precision``, returned in float32: the landmark graph's edges."""
        with self._autocast("landmark_precision"):
            return self.low_level_value(observation, achieved_goal, target).float()

    def _high_actor_step(self, batch: SegmentBatch, inputs: th.Tensor) -> dict[str, float]:
        """-Q1 plus the guidance terms of HRAC (adjacency) and HIGL/ACLG (landmark)."""
        high, scheme = self.policy.high, self.subgoal_scheme
        unit = high.actor(inputs)
        loss = -high.critic.q1(inputs, unit).mean()
        target = scheme.target(scheme.from_unit(unit), batch.achieved_goal)
        stats = {}
        if self.adjacency_coef > 0:
            adjacency = adjacency_constraint(self.adjacency_network, batch.achieved_goal, target, self.adjacency_zeta)
            loss = loss + self.adjacency_coef * adjacency
            stats["adjacency_loss"] = float(adjacency.item())
        # Before the first graph exists no landmark term is applied. The reference code instead uses an infinite
        # landmark whose NaN direction leaves sg_pseudo = ag, so ACLG's term is ||sg||^2 until step 60k.
        if self.landmark_loss is not None and self.landmark_graph.n_landmarks > 0:
            k = self.landmark_batch_size or len(target)  # samples are in random order: the first k are a sub-batch
            achieved_goal = batch.achieved_goal[:k]
            landmark, plan = self.landmark_graph.select(
                batch.observation[:k],
                achieved_goal,
                batch.desired_goal[:k],
                self.landmark_value,
                self.landmark_clip_value,
                self.landmark_goal_threshold,
            )
            guidance = landmark_guidance(
                self.landmark_loss,
                achieved_goal,
                landmark,
                target[:k],
                self.landmark_shift,
                getattr(self, "adjacency_network", None),
                self.adjacency_zeta,
            )
            loss = loss + self.landmark_coef * guidance
            stats.update(
                {
                    "landmark_loss": float(guidance.item()),
                    "landmarks/mean_path_value": float(plan.path_value),
                    "landmarks/goal_fraction": float(plan.goal_fraction),
                }
            )
        stats["high_actor_loss"] = self._apply_actor_loss(high, loss, "high_actor_loss")
        return stats

    def refresh_landmarks(self) -> None:
        """Choose coverage landmarks from the low-level buffer, add the novelty queue, rebuild the graph."""
        low = self.replay_buffer.low
        if len(low) == 0:
            return
        idx = low.ring.sample_indices(self.landmark_initial_samples, self._generator)
        rows = low.ring.rows(idx)
        obs, ag = select_coverage_landmarks(rows["observation"], rows["achieved_goal"], self.n_coverage_landmarks)
        n_coverage = obs.shape[0]
        if len(self.novelty_queue) > 0:
            obs = th.cat([obs, self.novelty_queue.observations])
            ag = th.cat([ag, self.novelty_queue.achieved_goals])
        self.landmark_graph.build(obs, ag, self.landmark_value, self.landmark_clip_value, n_coverage)
        self.last_landmark_refresh = self.num_timesteps
        self.logger.record("landmarks/n_coverage", n_coverage)
        self.logger.record("landmarks/n_novelty", len(self.novelty_queue))

    def _train_adjacency(self) -> None:
        """Refit psi each time ``adjacency_train_freq`` new achieved goals have come in."""
        memory = self.adjacency_memory
        if memory.n_new_goals < self.adjacency_train_freq or memory.n_cells < 2:
            return
        self.adjacency_network.requires_grad_(True)
        loss = fit_adjacency(
            self.adjacency_network,
            self.adjacency_optimizer,
            memory,
            epochs=self.adjacency_epochs,
            batch_size=self.adjacency_batch_size,
            pairs_per_epoch=self.adjacency_pairs_per_epoch,
            margin_pos=self.adjacency_margins[0],
            margin_neg=self.adjacency_margins[1],
            generator=self._generator,
        )
        self.adjacency_network.requires_grad_(False)
        memory.reset_new_goals()
        self.logger.record("train/adjacency_network_loss", loss)
        self.logger.record("adjacency/n_cells", memory.n_cells)
        self.logger.record("adjacency/n_adjacent_pairs", memory.n_adjacent_pairs)

    def train_dynamics(self) -> None:
        """One training round of the dynamics ensemble (called by ``DynamicsTrainingCallback``); its model health
        is logged and appended to ``dynamics_history``."""
        holdout_fraction = self.dynamics.holdout_fraction
        if not gcmr.can_train(self.replay_buffer, self._dynamics_data, holdout_fraction):
            return
        self.policy.set_training_mode(True)
        rows = gcmr.training_rows(self.replay_buffer, self._dynamics_data, holdout_fraction, self._generator)
        fit = gcmr.train_round(self.dynamics, rows, self._generator)
        self.last_dynamics_fit = self.num_timesteps
        self.dynamics_history.append(gcmr.health_row(self.num_timesteps, fit))
        gcmr.record_fit(self.logger, fit)

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.policy.low.critic_optimizer, self.policy.high.critic_optimizer])
        logs: dict[str, list[float]] = {}

        def record(stats: dict[str, float]) -> None:
            for key, value in stats.items():
                logs.setdefault(key, []).append(value)

        for _ in range(gradient_steps):
            self._n_updates += 1
            self._train_low(batch_size, self._n_updates % self.policy_delay == 0, logs)
        # One high-level step per high_train_freq env steps since learning started (no catch-up burst).
        due = max(0, self.num_timesteps - self.learning_starts) // self.high_train_freq
        if len(self.replay_buffer.high) > 0:
            for _ in range(due - self._n_high_updates):
                self._n_high_updates += 1
                batch = self.replay_buffer.high.sample(self.high_batch_size, self._generator)
                record(self._train_high(batch, self._n_high_updates % self.high_policy_delay == 0))
        self._n_high_updates = due
        if self.uses_adjacency:
            self._train_adjacency()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/n_high_updates", self._n_high_updates, exclude="tensorboard")
        if self.on_non_finite == "skip":
            self.logger.record("train/skipped_updates", self._n_skipped_updates)
        if self._subgoal_distances:
            self.logger.record("rollout/subgoal_distance", float(np.mean(self._subgoal_distances)))
        for key, values in logs.items():
            finite = [value for value in values if np.isfinite(value)]
            self.logger.record(key if "/" in key else f"train/{key}", float(np.mean(finite)) if finite else float("nan"))

    # ---------------------------------------------------------------- save / load
    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "subgoal_scheme",
            "_generator",
            "_recorder",
            "_subgoal",
            "_segment_steps",
            "_dims",
            "_low_noise_unit",
            "_subgoal_distances",
            "precisions",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return [*POLICY_STATE_DICTS, *auxiliary_networks(vars(self))], []

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfHierarchicalTD3],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfHierarchicalTD3:
        """SB3's ``load``, after checking that the zip is a complete HierarchicalTD3 zip and that ``kwargs`` keep
        the features it was saved with (a clear error otherwise, before anything is built). Integral floats in
        ``kwargs`` (the zoo's ``--hyperparams`` on a resumed run) are taken as integers, as by the constructor."""
        label = path
        if isinstance(path, io.BufferedIOBase):  # read once, checked and loaded from the same bytes
            label, path = getattr(path, "name", "the file object"), io.BytesIO(path.read())
        data, params, _ = load_from_zip_file(path, device="cpu", custom_objects=custom_objects, load_data=True)
        if isinstance(path, io.BytesIO):
            path.seek(0)
        defaults = {name: p.default for name, p in inspect.signature(cls.__init__).parameters.items()}
        check_saved_model(label, data, params or {}, kwargs, defaults)
        warn_changed_dynamics_defaults(label, data, kwargs, defaults)
        kwargs = integral_arguments(integer_parameters(cls.__init__), kwargs)
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """SB3's ``save``, through a temporary file renamed into place: an interrupted save leaves the
        previous file intact instead of a truncated one."""
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude, include)
        else:
            write_atomically(path, ".zip", lambda partial: super(HierarchicalTD3, self).save(partial, exclude, include))

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Both levels' buffers, written through a temporary file renamed into place (see ``save``)."""
        if isinstance(path, io.BufferedIOBase):
            super().save_replay_buffer(path)
        else:
            write_atomically(path, ".pkl", super().save_replay_buffer)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """Load both levels' buffers saved by ``save_replay_buffer``; refused unless they fit this model."""
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, HierarchicalReplayBuffer):
            raise ValueError(
                f"{path} holds a {type(buffer).__name__}, not a HierarchicalReplayBuffer saved by HierarchicalTD3."
            )
        differs = buffer.mismatch(self.replay_buffer)
        if differs:
            found = ", ".join(f"{key} {saved} in the buffer but {ours} in this model" for key, (saved, ours) in differs.items())
            raise ValueError(
                f"The replay buffer {path} does not fit this model: {found}. Load a buffer saved by a model of the "
                "same task and subgoal_freq."
            )
        buffer.device = self.device
        self.replay_buffer = buffer


def _contains_callback(callback: MaybeCallback, kind: type[BaseCallback]) -> bool:
    if isinstance(callback, kind):
        return True
    if isinstance(callback, CallbackList):
        return _contains_callback(callback.callbacks, kind)
    return isinstance(callback, list) and any(_contains_callback(c, kind) for c in callback)
