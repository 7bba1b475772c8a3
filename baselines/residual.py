"""Residual control on a named scripted controller, as one Gymnasium wrapper.

:class:`ResidualOnController` builds the base controller by name
(:func:`baselines.make_controller`) and applies :class:`exo_gym.wrappers.ResidualAction`.
It is the wrapper RL Baselines3 Zoo's ``env_wrapper`` key names, e.g.::

    env_wrapper:
      - baselines.residual.ResidualOnController:
          base: blf-ftc
          scale: 0.02
          decision_period: 10
"""

from __future__ import annotations

import gymnasium as gym

from baselines.controllers import CONTROLLER_FACTORIES, make_controller
from exo_gym.wrappers import ResidualAction

__all__ = ["BASES", "ResidualOnController", "make_base"]

#: Base names a residual agent can sit on (``none``: the agent acts alone).
BASES: tuple[str, ...] = (*CONTROLLER_FACTORIES, "none")


def make_base(name: str, env: gym.Env):
    """The base controller ``name`` built from ``env`` (``None`` for ``"none"``)."""
    if name not in BASES:
        raise ValueError(f"base must be one of {list(BASES)}, got {name!r}")
    return None if name == "none" else make_controller(name, env)


class ResidualOnController(ResidualAction, gym.utils.RecordConstructorArgs):
    """:class:`exo_gym.wrappers.ResidualAction` over the scripted controller named ``base``.

    Its arguments are recorded in ``env.spec`` (Gymnasium's ``RecordConstructorArgs``), so
    ``env.spec.make()`` and Gymnasium's ``check_env`` rebuild it, with a fresh controller.

    Args:
        env: an exo_gym env (``gym.make(...)``).
        base: a controller name of :data:`BASES` (``"none"``: the agent acts alone).
        scale: residual authority, in units of the normalised action.
        decision_period: control ticks per agent step.
    """

    def __init__(self, env: gym.Env, base: str = "blf-ftc", scale: float = 0.1, decision_period: int = 1) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, base=base, scale=scale, decision_period=decision_period)
        super().__init__(env, make_base(base, env), scale=scale, decision_period=decision_period)
        self.base_name = base
