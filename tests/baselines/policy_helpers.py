"""Test-only policy wrappers shared by the baselines tests."""

from __future__ import annotations


class EveryRow:
    """The wrapped policy without ``set_active``: the batched loop computes every env at every period."""

    def __init__(self, inner) -> None:  # noqa: ANN001
        self.inner, self.name = inner, inner.name

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return self.inner.predict(obs, state, episode_start, deterministic)

    def reset(self, n_envs=None) -> None:  # noqa: ANN001
        self.inner.reset(n_envs)
