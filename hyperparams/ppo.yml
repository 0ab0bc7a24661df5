# rl-baselines3-zoo hyper-parameters for PPO on GridNav, the settings of agents.baselines.PPOConfig
# (GridNavCNN features, potential-based shaping from the Dijkstra distance). From a checkout:
#   python -m rl_zoo3.train --algo ppo --env GridNav-8x8-v1 --gym-packages gridnav_env --conf-file hyperparams/ppo.yml
# policy_kwargs is evaluated by the zoo; __import__ reaches the package's feature extractor from there.

GridNav-8x8-v1:
  n_timesteps: !!float 1e+05
  policy: 'MlpPolicy'
  n_envs: 8
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-16x16-v1:
  n_timesteps: !!float 3e+05
  policy: 'MlpPolicy'
  n_envs: 8
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"

GridNav-28x28-v1:
  n_timesteps: !!float 8e+05
  policy: 'MlpPolicy'
  n_envs: 8
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, features_extractor_kwargs=dict(features_dim=128), net_arch=[64])"
