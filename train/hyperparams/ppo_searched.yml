# Residual PPO on harsh-v1 with the best trial of the Optuna search
# (docs/figures/search/ppo-harsh-v1.log, trial 16, 9307 on the evaluation seeds against
# blf-chain's 8604): the harsh-v1 recipe of ppo.yml with log-std -1, 10 epochs,
# gamma = lambda = 0.9, learning rate 1e-4 and two hidden layers of 256. Use with
#     python -m train --algo ppo --env exo_gym/ExoKneeEHA-Harsh-v1 -conf train/hyperparams/ppo_searched.yml
exo_gym/ExoKneeEHA-Harsh-v1:
  n_timesteps: 600000
  n_envs: 16
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: 9.962469694538857e-05
  gamma: 0.9
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[256, 256], log_std_init=-1.0)"
  env_kwargs:
    max_episode_steps: 4000
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.05
        decision_period: 10
  callback:
    - train.callbacks.ResidualInit
    - train.callbacks.ProtocolSeeds
