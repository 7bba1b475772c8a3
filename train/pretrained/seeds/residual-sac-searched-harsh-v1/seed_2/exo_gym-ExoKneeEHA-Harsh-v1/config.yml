!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 128
  - - buffer_size
    - 300000
  - - callback
    - - train.callbacks.ResidualInit:
          initial_log_std: -3.0
          warmup_steps: 5000
          warmup_updates: 2000
      - train.callbacks.ProtocolSeeds
  - - ent_coef
    - auto_0.01
  - - env_kwargs
    - max_episode_steps: 4000
  - - env_wrapper
    - - baselines.residual.ResidualOnController:
          base: blf-chain
          decision_period: 10
          scale: 0.1
  - - gamma
    - 0.9
  - - gradient_steps
    - 1
  - - learning_rate
    - 7.001651102445419e-05
  - - learning_starts
    - 1000
  - - n_timesteps
    - 60000
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=[64, 64])
  - - tau
    - 0.005
  - - train_freq
    - 1
