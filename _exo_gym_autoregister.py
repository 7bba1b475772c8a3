"""Registers exo_gym's environments with Gymnasium as soon as Gymnasium is imported.

Gymnasium 1.x no longer loads the ``gymnasium.envs`` entry-point group, so
``gym.make("exo_gym/ExoKneeEHA-v0")`` would fail in a program that never imports
``exo_gym``. ``exo_gym.pth`` (installed next to this module) imports this module at
interpreter start-up; it only adds a finder to ``sys.meta_path`` that, once the
``gymnasium`` package has finished importing, calls :func:`exo_gym.register_envs`
(which imports nothing heavy). Nothing else is imported at start-up.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            try:
                import exo_gym

                exo_gym.register_envs()
            except Exception:  # never break `import gymnasium` because of exo_gym
                pass

        loader.exec_module = exec_then_register
        return spec


def install() -> None:
    """Add the finder unless gymnasium is already imported (then register right away)."""
    if "gymnasium" in sys.modules:
        import exo_gym

        exo_gym.register_envs()
    elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())
