"""exo-gym: a Gymnasium benchmark for fault-tolerant control of an EHA exoskeleton knee.

Importing the package registers its environments (the Gymnasium 1.x convention of
ale-py and gymnasium-robotics)::

    import gymnasium as gym
    import exo_gym

    gym.register_envs(exo_gym)  # a no-op that keeps linters from removing the import
    env = gym.make("exo_gym/ExoKneeEHA-v0")

or, without an explicit import, ``gym.make("exo_gym:exo_gym/ExoKneeEHA-v0")`` (Gymnasium
imports the module before the colon). Nothing runs at interpreter start-up.
"""

from __future__ import annotations

from exo_gym import _numba_inline

__version__ = "0.2.0"

#: The ideal plant (scenarios ``paper`` and ``random``, default ``random``).
ENV_ID = "exo_gym/ExoKneeEHA-v0"
#: The realistic tier: random episodes with the sensing and actuation chain and the limb.
REALISTIC_ENV_ID = "exo_gym/ExoKneeEHA-Realistic-v0"
#: The harsh tier: slower valves, more delay, sensor faults, stuck valve, leakage growth.
HARSH_ENV_ID = "exo_gym/ExoKneeEHA-Harsh-v0"
#: The realistic tier with the v1 hydraulics: orifice flow, seal friction, air, the wearer's torque.
REALISTIC_V1_ENV_ID = "exo_gym/ExoKneeEHA-Realistic-v1"
#: The harsh tier with the v1 hydraulics.
HARSH_V1_ENV_ID = "exo_gym/ExoKneeEHA-Harsh-v1"
#: harsh-v1 with stuck-valve windows of 10-50 ms (harsh-v1: 10-100 ms), the hardest tier that is solvable.
HARSH_V2_ENV_ID = "exo_gym/ExoKneeEHA-Harsh-v2"
#: Every registered ID and the scenario it defaults to.
ENV_IDS: dict[str, str] = {
    ENV_ID: "random",
    REALISTIC_ENV_ID: "realistic",
    HARSH_ENV_ID: "harsh",
    REALISTIC_V1_ENV_ID: "realistic-v1",
    HARSH_V1_ENV_ID: "harsh-v1",
    HARSH_V2_ENV_ID: "harsh-v2",
}


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent; called on import)."""
    from gymnasium.envs.registration import register, registry

    for env_id, scenario in ENV_IDS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point="exo_gym.env:ExoKneeEHAEnv",
            vector_entry_point="exo_gym.vector:ExoKneeEHAVectorEnv",
            max_episode_steps=20000,
            kwargs={"scenario": scenario},
        )


_numba_inline.apply()  # before anything compiles: numba's inliner made cold compiles 4x slower
register_envs()
