# Residual RecurrentPPO (sb3-contrib, zoo algo name ppo_lstm) for the harsh tier, where
# sensor faults make the observation non-Markov: an LSTM over the residual observation.
# The harsh entry is the recipe of the shipped residual-ppo-harsh (ppo.yml's harsh entry:
# blf-chain, scale 0.05, decision period 10, 4 envs, n_steps 1024, batch 256, 5 epochs,
# lr 3e-4, gamma 0.98, log_std_init -2) with the LSTM policy on top; n_timesteps from a
# timing probe (16k steps alone, 1 thread: ~9 s per 4096-step rollout after ~90 s of
# start-up) for ~30-35 min: 720,896 = 176 rollouts of 4 x 1024; see docs/training.md.
default: &residual_ppo_lstm
  n_timesteps: 1500000
  n_envs: 4
  policy: MlpLstmPolicy
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64], lstm_hidden_size=64, log_std_init=-2.0)"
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

exo_gym/ExoKneeEHA-Harsh-v0:
  <<: *residual_ppo_lstm
  n_timesteps: 720896
  env_wrapper:
    - baselines.residual.ResidualOnController:
        base: blf-chain
        scale: 0.05
        decision_period: 10
