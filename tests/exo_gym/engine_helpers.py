"""Test-only helpers over :class:`exo_gym.engine.Engine`: fixed keys, the state as an (n, 4) array, record equality."""

from __future__ import annotations

from typing import Any

import numpy as np

from exo_gym.config import EnvConfig
from exo_gym.engine import Engine, _reset_all

#: The plant state's fields, in the order (y, dy/dt, P1, P2) of ``plant.rhs_vector``.
X_FIELDS = ("y_m", "v_m_s", "p1_pa", "p2_pa")


def make_engine(
    n: int = 1, key: int = 123, keys: Any = None, max_episode_steps: int | None = None, **config: Any
) -> Engine:
    """An engine of ``n`` envs whose first episodes are drawn from base keys ``key, key + 1, ...`` (or ``keys``)."""
    e = Engine(n, EnvConfig(**config), max_episode_steps)
    base = np.arange(key, key + n, dtype=np.uint64) if keys is None else np.asarray(keys, dtype=np.uint64)
    e.b.base_keys[:] = base
    e.b.episodes[:] = 0
    e.started[:] = True
    _reset_all(n, np.ones(n, dtype=bool), e.b, e.templates, e.cfg)
    return e


def states(b) -> np.ndarray:
    """The (n, 4) plant state (y, dy/dt, P1, P2) of a batch."""
    return np.stack([b.state[f] for f in X_FIELDS], axis=-1)


def set_state(b, i: int, x) -> None:
    """Write (y, dy/dt, P1, P2) into env ``i`` (also the velocity estimate's memory)."""
    for j, f in enumerate(X_FIELDS):
        b.state[f][i] = x[j]
    b.state["v_est"][i] = x[1]


def same(a, b) -> bool:
    """Bit-for-bit equality of two (structured) arrays or records of one dtype."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def config_kwargs(config: EnvConfig) -> dict[str, Any]:
    """The fields of a configuration as keyword arguments (to build an engine like an env's)."""
    return {f: getattr(config, f) for f in type(config).__dataclass_fields__}


#: Info entries a trajectory records besides observations, rewards and the end flags.
TRAJECTORY_INFO = ("error", "u", "valve_opening", "y_p_measured", "sensor_fault_position", "sensor_fault_pressure_bore")


class Trajectory:
    """Observations, rewards, terminations, truncations and some info entries of one run."""

    def __init__(self, obs, info):
        self.rows = {"obs": [obs], "rew": [], "term": [], "trunc": []}
        for key in TRAJECTORY_INFO:
            self.rows[key] = [info[key]]

    def add(self, obs, r, te, tr, info):
        for key, value in zip(("obs", "rew", "term", "trunc"), (obs, r, te, tr), strict=True):
            self.rows[key].append(value)
        for key in TRAJECTORY_INFO:
            self.rows[key].append(info[key])

    def arrays(self):
        return {k: np.array(v) for k, v in self.rows.items()}


def single_trajectory(seed, actions, env_id: str | None = None, **kwargs):
    """Run a single env with Gymnasium NEXT_STEP autoreset semantics by hand."""
    import gymnasium as gym

    import exo_gym

    env = gym.make(env_id or exo_gym.ENV_ID, **kwargs)
    traj = Trajectory(*env.reset(seed=seed))
    pending = False
    for a in actions:
        if pending:
            obs, info = env.reset()
            r, te, tr = 0.0, False, False
        else:
            obs, r, te, tr, info = env.step(a)
        pending = te or tr
        traj.add(obs, r, te, tr, info)
    return traj.arrays()


def vector_trajectory(venv, seed, actions):
    """The same record of a vector env's run (arrays over sub-envs)."""
    traj = Trajectory(*venv.reset(seed=seed))
    for a in actions:
        traj.add(*venv.step(a))
    return traj.arrays()
