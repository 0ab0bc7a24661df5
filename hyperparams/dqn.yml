# rl-baselines3-zoo hyper-parameters for DQN on GridNav, the settings of agents.baselines.DQNConfig
# (GridNavCNN features, potential-based shaping from the Dijkstra distance, step_penalty 0.1 so that the
# action gaps exceed the Q errors: see the README). gridnav decays the learning rate linearly from 3e-4 to
# 3e-5 (DQNConfig.learning_rate_final); the zoo's 'lin_' schedules end at 0, so the rate here is constant.
# gridnav trains on its native vector env (--vec-env native); the zoo uses DummyVecEnv. From a checkout:
#   python -m rl_zoo3.train --algo dqn --env GridNav-8x8-v1 --gym-packages gridnav_env --conf-file hyperparams/dqn.yml
# policy_kwargs is evaluated by the zoo; __import__ reaches the package's feature extractor from there.

GridNav-8x8-v1:
  n_timesteps: !!float 1.5e+05
  policy: 'MlpPolicy'
  n_envs: 16
  buffer_size: 150000
  learning_starts: 10000
  batch_size: 256
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 16000
  exploration_fraction: 0.25
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 3e-4
  gamma: 0.99
  max_grad_norm: 5
  n_steps: 3
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99, step_penalty: 0.1}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-16x16-v1:
  n_timesteps: !!float 3e+05
  policy: 'MlpPolicy'
  n_envs: 16
  buffer_size: 300000
  learning_starts: 20000
  batch_size: 256
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 32000
  exploration_fraction: 0.25
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 3e-4
  gamma: 0.99
  max_grad_norm: 5
  n_steps: 3
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99, step_penalty: 0.1}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-28x28-v1:
  n_timesteps: !!float 6e+05
  policy: 'MlpPolicy'
  n_envs: 16
  buffer_size: 300000
  learning_starts: 20000
  batch_size: 256
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 32000
  exploration_fraction: 0.25
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 3e-4
  gamma: 0.99
  max_grad_norm: 5
  n_steps: 3
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99, step_penalty: 0.1}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"
