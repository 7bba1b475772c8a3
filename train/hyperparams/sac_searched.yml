# Residual SAC on harsh-v1 with the best trial of the Optuna search
# (docs/figures/search/sac-harsh-v1.log, trial 13, 10191 on the evaluation seeds against
# blf-chain's 8604; 30 trials of 30k agent steps): the harsh-v1 recipe of sac.yml (blf-chain
# base, scale 0.1, decision period 10, zero-initialised residual) with the trial's learning
# rate (7e-5), discount (0.9), batch (128), Polyak rate (0.005) and width (64), 60k agent steps
# (twice the search's budget). Use with
#     python -m train --algo sac --env exo_gym/ExoKneeEHA-Harsh-v1 -conf train/hyperparams/sac_searched.yml
exo_gym/ExoKneeEHA-Harsh-v1:
  n_timesteps: 60000
  policy: MlpPolicy
  learning_rate: 7.001651102445419e-05
  buffer_size: 300000
  batch_size: 128
  gamma: 0.9
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  ent_coef: auto_0.01
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    max_episode_steps: 4000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.1
        decision_period: 10
  callback:
    - train.callbacks.ResidualInit:
        initial_log_std: -3.0
        warmup_steps: 5000
        warmup_updates: 2000
    - train.callbacks.ProtocolSeeds
