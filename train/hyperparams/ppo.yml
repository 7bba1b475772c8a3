# PPO hyperparameters (rl-baselines3-zoo layout).
default: &ppo_default
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-2.0)"
  residual:
    scale: 0.1
    decision_period: 10
    zero_init_actor: true
  env:
    scenario: random
    max_episode_steps: 4000
  n_envs: 4

exo_gym/ExoKneeEHA-v0:
  <<: *ppo_default
