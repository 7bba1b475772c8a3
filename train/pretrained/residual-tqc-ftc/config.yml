!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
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
          base: blf-ftc
          decision_period: 10
          scale: 0.02
  - - gamma
    - 0.9
  - - gradient_steps
    - 1
  - - learning_rate
    - 0.0001
  - - learning_starts
    - 1000
  - - n_timesteps
    - 150000
  - - policy
    - MlpPolicy
  - - policy_kwargs
    - dict(net_arch=[64, 64], n_critics=2, n_quantiles=25)
  - - tau
    - 0.01
  - - top_quantiles_to_drop_per_net
    - 2
  - - train_freq
    - 1
