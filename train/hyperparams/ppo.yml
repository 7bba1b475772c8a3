# Residual PPO (RL Baselines3 Zoo layout). 4 training envs (the native batched VecEnv,
# train/native.py), zero-initialised
# action head (train.callbacks.ResidualInit; on-policy: no warm-up), evaluation on seeds
# 5000-5009 (train.callbacks.ProtocolSeeds).
default: &residual_ppo
  n_timesteps: 1500000
  n_envs: 4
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
  env_kwargs:
    max_episode_steps: 4000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-ftc
        scale: 0.1
        decision_period: 10
  callback:
    - train.callbacks.ResidualInit
    - train.callbacks.ProtocolSeeds

exo_gym/ExoKneeEHA-v0: *residual_ppo

# Realistic and harsh tiers: residual on blf-chain; scales as in
# sac.yml for realistic (0.02); harsh 0.05, half of sac.yml's 0.1, after residual SAC at
# 0.1 scored below blf-chain on the evaluation seeds during its first 30k steps.
# 600k steps: ~15 min with two runs at once (see docs/training.md).
exo_gym/ExoKneeEHA-Realistic-v0:
  <<: *residual_ppo
  n_timesteps: 600000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.02
        decision_period: 10

exo_gym/ExoKneeEHA-Harsh-v0:
  <<: *residual_ppo
  n_timesteps: 600000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.05
        decision_period: 10

# The v1 tiers (orifice flow, seal friction, air, the wearer): the recipes of their v0
# tiers on blf-chain's v1 design, with the same 4096 samples per rollout from 16 envs
# (16 x 256) instead of 4 x 1024: on the native batched VecEnv that trains 4.6x faster
# than DummyVecEnv (benchmarks/training.py), against 2.4x at 4 envs.
exo_gym/ExoKneeEHA-Realistic-v1:
  <<: *residual_ppo
  n_timesteps: 600000
  n_envs: 16
  n_steps: 256
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.02
        decision_period: 10

exo_gym/ExoKneeEHA-Harsh-v1:
  <<: *residual_ppo
  n_timesteps: 600000
  n_envs: 16
  n_steps: 256
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.05
        decision_period: 10
