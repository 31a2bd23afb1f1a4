# TD3 + HER: the flat goal-conditioned baseline of the learning benchmark (python -m sb3_hrl.benchmark learn).
# Run by the zoo: python -m rl_zoo3.train --algo td3 --env PointMazeU-v0 -conf sb3_hrl/benchmark/td3_her.yml
# RL-Zoo3 ships no TD3 + HER entry, so these are its usual HER settings (the HerReplayBuffer blocks of its
# tqc.yml / sac.yml: 'future' goals, 4 relabeled goals per transition, gamma 0.95, learning rate 1e-3,
# TimeFeatureWrapper) with its TD3 defaults for MuJoCo (Gaussian action noise 0.1, 400-300 networks, batch 256,
# tau 0.005; its Fetch HER blocks use tau 0.05 with batch 2048 and 512x3 networks, too slow for 2 cores).
# learning_starts covers two episodes (500 steps on the mazes, 100 on the arms): HER cannot sample before the
# first episode has ended. The arm tasks have no TimeFeatureWrapper (time_feature=False in sb3_hrl/envs/tasks.py,
# as the reference's arm observations carry no clock), so their blocks set env_wrapper to null, which the zoo
# reads as no wrapper; n_timesteps is each task's n_timesteps there.
# Nothing here was tuned on the maze or its evaluation goal.

PointMazeU-v0: &td3-her
  n_timesteps: !!float 5e5
  policy: 'MultiInputPolicy'
  env_wrapper:
    - sb3_hrl.envs.wrappers.TimeFeatureWrapper
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  learning_rate: !!float 1e-3
  gamma: 0.95
  tau: 0.005
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[400, 300])"

AntMazeU-v0:
  <<: *td3-her
  n_timesteps: !!float 7e5

Reacher3D-v0:
  <<: *td3-her
  n_timesteps: !!float 5e5
  env_wrapper: null
  learning_starts: 200

PusherGoal-v0:
  <<: *td3-her
  n_timesteps: !!float 5e5
  env_wrapper: null
  learning_starts: 200

FetchPushGoal-v0:
  <<: *td3-her
  n_timesteps: !!float 5e5
  env_wrapper: null
  learning_starts: 200

FetchPickAndPlaceGoal-v0:
  <<: *td3-her
  n_timesteps: !!float 1e6
  env_wrapper: null
  learning_starts: 200

# gymnasium-robotics' own goal envs as registered (sb3_hrl/envs/tasks.py STOCK_FAMILIES): the mazes report success as
# info['success'], which SuccessInfoWrapper copies to the 'is_success' that the zoo's evaluation reads.
PointMaze_UMaze-v3: &td3-her-stock-maze
  <<: *td3-her
  env_wrapper:
    - sb3_hrl.envs.wrappers.SuccessInfoWrapper
    - sb3_hrl.envs.wrappers.TimeFeatureWrapper
  learning_starts: 600

PointMaze_Medium-v3:
  <<: *td3-her-stock-maze
  learning_starts: 1200

PointMaze_Large-v3:
  <<: *td3-her-stock-maze
  n_timesteps: !!float 1e6
  learning_starts: 1600

AntMaze_UMaze-v5:
  <<: *td3-her-stock-maze
  n_timesteps: !!float 7e5
  learning_starts: 1400

AntMaze_Medium-v5:
  <<: *td3-her-stock-maze
  n_timesteps: !!float 1e6
  learning_starts: 2000

AntMaze_Large-v5:
  <<: *td3-her-stock-maze
  n_timesteps: !!float 1.2e6
  learning_starts: 2000

FetchPush-v4:
  <<: *td3-her
  env_wrapper: null
  learning_starts: 100

FetchPickAndPlace-v4:
  <<: *td3-her
  n_timesteps: !!float 1e6
  env_wrapper: null
  learning_starts: 100

FetchReach-v4:
  <<: *td3-her
  n_timesteps: !!float 1e5
  env_wrapper: null
  learning_starts: 100
