# PPO on GridNav-8x8 trained under the paper's attack: every episode's map gets 2 obstacles chosen against the
# shipped VIN's path (attacks.ObstacleAttackWrapper; a named victim, so the file stays plain YAML). From a checkout:
#   python -m rl_zoo3.train --algo ppo --env GridNav-8x8-v1 --gym-packages gridnav_env --conf-file hyperparams/ppo_attacked.yml

GridNav-8x8-v1:
  n_timesteps: !!float 6e+04
  policy: 'MlpPolicy'
  n_envs: 8
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-4
  gamma: 0.99
  ent_coef: 0.01
  env_kwargs: {shaping_scale: 0.1, shaping_gamma: 0.99}
  env_wrapper:
    - attacks.ObstacleAttackWrapper: {victim: vin, n_obstacles: 2, strategy: paper}
  policy_kwargs: "dict(features_extractor_class=__import__('agents.features').features.GridNavCNN, net_arch=[64])"
