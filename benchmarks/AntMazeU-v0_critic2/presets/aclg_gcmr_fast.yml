# aclg_gcmr_fast (hyperparams/aclg_gcmr_fast.yml) on AntMazeU-v0 with 2 low-level critic updates per env step while
# the penalty is on, where the preset makes 1 and the paper 5; the penalty stays on every 2nd critic update. Every
# other value is the preset's. An ablation: whether part of the paper's critic schedule keeps the low level's pace
# within the preset's price.

AntMazeU-v0:
  n_timesteps: 700000
  policy: 'MultiInputPolicy'
  env_wrapper: ['sb3_hrl.envs.wrappers.TimeFeatureWrapper']
  learning_rate: 0.001
  actor_learning_rate: 0.0001
  buffer_size: 200000
  high_buffer_size: 200000
  learning_starts: 500
  batch_size: 128
  high_batch_size: 128
  tau: 0.005
  gamma: 0.95
  high_gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  high_train_freq: 10
  policy_delay: 1
  high_policy_delay: 1
  subgoal_freq: 10
  relative_subgoals: true
  subgoal_range: 10.0
  high_reward_scale: 0.1
  low_reward_scale: 1.0
  high_noise_sigma: 1.0
  low_noise_sigma: 0.033
  correction: 'model'
  n_correction_candidates: 4
  policy_kwargs: 'dict(net_arch=[300, 300])'
  adjacency_coef: 20.0
  adjacency_factor: 0.5
  adjacency_margins: [1.0, 1.2]
  adjacency_train_freq: 50000
  adjacency_epochs: 25
  landmark_coef: 1.0
  n_coverage_landmarks: 60
  n_novelty_landmarks: 60
  landmark_start_step: 60000
  landmark_refresh_freq: 10
  landmark_shift: 2.0
  landmark_clip_value: -38.0
  landmark_goal_threshold: -10.0
  novelty_close_threshold: 0.2
  soft_relabel_shift: 20.0
  gradient_penalty_coef: 1.0
  rollout_planning_coef: 0.0005
  dynamics_start_step: 20000
  dynamics_train_freq: 2000
  gcmr_start_step: 20000
  landmark_loss: 'aclg'
  soft_relabel_norm: 'batch'
  gradient_penalty_freq: 2
  critic_updates_per_step: 2
  rollout_planning_freq: 10
  gradient_penalty_probes: 2
  rollout_planning_goals: 1
  rollout_planning_subgoals: 1
  dynamics_kwargs: {max_updates: 250}

