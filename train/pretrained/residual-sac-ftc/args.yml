algo: sac
base: blf-ftc
timesteps: 150000
seed: 0
n_envs: null
log_dir: logs
run_name: residual-sac-ftc
resume: null
params:
- residual.scale=0.05
eval_freq: 10000
eval_episodes: 5
checkpoint_freq: 50000
progress_bar: false
verbose: 0
