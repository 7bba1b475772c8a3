!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - callback
    - - train.callbacks.ResidualInit
      - train.callbacks.ProtocolSeeds
  - - clip_range
    - 0.2
  - - ent_coef
    - 0.0
  - - env_kwargs
    - max_episode_steps: 4000
  - - env_wrapper
    - - baselines.residual.ResidualOnController:
          base: blf-chain
          decision_period: 10
          scale: 0.05
  - - gae_lambda
    - 0.9
  - - gamma
    - 0.9
  - - learning_rate
    - 9.962469694538857e-05
  - - n_envs
    - 16
  - - n_epochs
    - 10
  - - n_steps
    - 256
  - - n_timesteps
    - 600000
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=[256, 256], log_std_init=-1.0)
