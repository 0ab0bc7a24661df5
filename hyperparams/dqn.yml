# rl-baselines3-zoo hyper-parameters for DQN on GridNav, the settings of agents.baselines.DQNConfig
# (GridNavCNN features, potential-based shaping from the Dijkstra distance). From a checkout:
#   python -m rl_zoo3.train --algo dqn --env GridNav-8x8-v0 --gym-packages gridnav_env --conf-file hyperparams/dqn.yml
# policy_kwargs is evaluated by the zoo; __import__ reaches the package's feature extractor from there.

GridNav-8x8-v0:
  n_timesteps: !!float 1e+05
  policy: 'MlpPolicy'
  n_envs: 4
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 64
  train_freq: 2
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.3
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 2.5e-4
  gamma: 0.99
  max_grad_norm: 10
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-16x16-v0:
  n_timesteps: !!float 2e+05
  policy: 'MlpPolicy'
  n_envs: 4
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 64
  train_freq: 2
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.3
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 2.5e-4
  gamma: 0.99
  max_grad_norm: 10
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-28x28-v0:
  n_timesteps: !!float 3e+05
  policy: 'MlpPolicy'
  n_envs: 4
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 64
  train_freq: 2
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.3
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  learning_rate: !!float 2.5e-4
  gamma: 0.99
  max_grad_norm: 10
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"
