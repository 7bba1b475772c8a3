"""exo-gym: a Gymnasium benchmark for fault-tolerant control of an EHA exoskeleton knee.

Importing the package registers ``exo_gym/ExoKneeEHA-v0``.
"""

from __future__ import annotations

__version__ = "0.1.0"

ENV_ID = "exo_gym/ExoKneeEHA-v0"


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID in registry:
        return
    register(
        id=ENV_ID,
        entry_point="exo_gym.env:ExoKneeEHAEnv",
        vector_entry_point="exo_gym.vector:ExoKneeEHAVectorEnv",
        max_episode_steps=20000,
    )


register_envs()
