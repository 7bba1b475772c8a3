"""Scripted reference controllers for exo-gym, with Stable-Baselines3's ``predict`` interface.

``make_controller(name, env, **overrides)`` builds one; :data:`CONTROLLERS` lists the names.
"""

from baselines.controllers import (
    CONTROLLER_FACTORIES,
    BatchController,
    BLFController,
    PIDController,
    make_controller,
)
from baselines.runner import episode_metrics, run_episode, window_metrics

#: Names of the scripted controllers, in the order the CLI reports them.
CONTROLLERS: list[str] = list(CONTROLLER_FACTORIES)

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_FACTORIES",
    "BLFController",
    "BatchController",
    "PIDController",
    "episode_metrics",
    "make_controller",
    "run_episode",
    "window_metrics",
]
