# Residual PPO-Lagrangian (train/lagrangian.py): the residual PPO recipes of ppo.yml with a
# PID-controlled multiplier on the violation fraction (info["mean_cost"]) against a budget
# of 1 % of the control ticks. Gains: the proportional term moves the multiplier by the
# excess itself within one rollout (Kp 1: an excess of 0.5 gives lam 0.5); the integral
# adds half the excess per rollout (Ki 0.5), so a persistent excess of 0.1 doubles the
# penalty within ~20 rollouts (~80k agent steps of the 600k).
default: &residual_ppo_lag
  n_timesteps: 600000
  n_envs: 16
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  cost_budget: 0.01
  lagrangian_kp: 1.0
  lagrangian_ki: 0.5
  lagrangian_kd: 0.0
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-2.0)"
  env_kwargs:
    max_episode_steps: 4000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.02
        decision_period: 10
  callback:
    - train.callbacks.ResidualInit
    - train.callbacks.ProtocolSeeds

exo_gym/ExoKneeEHA-Realistic-v1: *residual_ppo_lag

exo_gym/ExoKneeEHA-Harsh-v1:
  <<: *residual_ppo_lag
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.05
        decision_period: 10
