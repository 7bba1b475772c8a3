"""Training residual RL agents with Stable-Baselines3 on top of exo-gym's controllers.

``python -m train --algo sac --base blf-ftc --timesteps 100000 --seed 0``; see
:mod:`train.cli` and ``docs/training.md``.
"""
