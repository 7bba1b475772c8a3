# Residual SAC (RL Baselines3 Zoo layout: one entry per env ID, `default` for any other,
# e.g. exo_gym/ExoKneeEHA-Realistic-v0). The recipe of the shipped residual-sac-ftc:
# scale 0.02 on blf-ftc, decision period 10 ticks, initial log-std -3, gamma 0.9, lr 1e-4,
# 150k agent steps on 2-s training episodes (env_kwargs), zero-initialised actor and
# critic warm-up (train.callbacks.ResidualInit), evaluation on seeds 5000-5009
# (train.callbacks.ProtocolSeeds; full 10-s episodes: the zoo gives env_kwargs to the
# training envs only).
default: &residual_sac
  n_timesteps: 150000
  policy: MlpPolicy
  learning_rate: 1.0e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.9
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  ent_coef: auto_0.01
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    max_episode_steps: 4000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-ftc
        scale: 0.02
        decision_period: 10
  callback:
    - train.callbacks.ResidualInit:
        initial_log_std: -3.0
        warmup_steps: 5000
        warmup_updates: 2000
    - train.callbacks.ProtocolSeeds

exo_gym/ExoKneeEHA-v0: *residual_sac

# Realistic and harsh tiers: residual on blf-chain, the best scripted
# controller of both tiers. Authority from blf-chain's own actions (one 4000-tick episode):
# realistic |a| ~0.04 (std 0.05, change over one 10-tick decision ~0.011) -> scale 0.02,
# the shipped residual-sac-ftc recipe; harsh |a| ~0.16 (std 0.25, saturates 4 % of ticks,
# change over 10 ticks ~0.2) -> scale 0.1. Harsh: gamma 0.95 (episodes terminate: a
# longer horizon sees the termination). n_timesteps from a timing probe (2 runs at once,
# 1 thread each, < 30 min per run); see docs/training.md.
exo_gym/ExoKneeEHA-Realistic-v0:
  <<: *residual_sac
  n_timesteps: 120000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.02
        decision_period: 10

exo_gym/ExoKneeEHA-Harsh-v0:
  <<: *residual_sac
  n_timesteps: 120000
  gamma: 0.95
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.1
        decision_period: 10

# The v1 tiers: the same recipes as their v0 tiers.
exo_gym/ExoKneeEHA-Realistic-v1:
  <<: *residual_sac
  n_timesteps: 120000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.02
        decision_period: 10

exo_gym/ExoKneeEHA-Harsh-v1:
  <<: *residual_sac
  n_timesteps: 120000
  gamma: 0.95
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.1
        decision_period: 10
