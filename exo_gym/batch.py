"""A batch of EHA envs as flat arrays, and the compiled loops that step and reset it.

:class:`Batch` is the engine under both :class:`exo_gym.env.ExoKneeEHAEnv` (a batch of
one) and :class:`exo_gym.vector.ExoKneeEHAVectorEnv`. It owns every per-env array, so a
step is one compiled call whatever the batch size.

Randomness. Each env has a 64-bit *base key*, drawn from the env's ``np_random`` when it
is reset with a seed, and an episode counter. Episode ``n`` of an env uses the key
``mix(base_key ^ mix(n))``; the scenario draw and the per-step ``rand(1)`` leakage terms
are elements of that key's counter-based stream (:func:`exo_gym.plant.uniform`). So a
seed fixes every episode bit for bit, and sub-env ``i`` of a vector env seeded ``s``
reproduces a single env seeded ``s`` exactly, autoresets included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from exo_gym.disturbances import DISTURBANCE_NAMES, paper_disturbances
from exo_gym.faults import fault_values, paper_faults
from exo_gym.params import GeometryParams, PlantParams
from exo_gym.plant import (
    C_DELTA_MAX,
    N_CFG,
    N_INFO,
    N_SIGNALS,
    OBS_FIELDS,
    mix64,
    observe_row,
    step_row,
)
from exo_gym.references import paper_reference
from exo_gym.scenarios import SCENARIOS, RandomScenarioConfig, draw_random, initial_state_on_reference
from exo_gym.signals import SIGNAL_WIDTH

__all__ = ["Batch", "EnvConfig"]


@dataclass(frozen=True, slots=True)
class EnvConfig:
    """Everything shared by the envs of a batch (validated by the env constructors)."""

    scenario: str = "random"
    plant: PlantParams = PlantParams()
    geometry: GeometryParams = GeometryParams()
    random_config: RandomScenarioConfig = RandomScenarioConfig()
    control_period_s: float = 5e-4
    n_substeps: int = 2
    k_c_m: float = 5e-4
    u_max: float = 800.0
    termination_multiple: float = 10.0
    reward_weights: tuple[float, float, float, float] = (0.25, 0.25, 0.5, 0.01)
    """(track, barrier, violation, effort) weights of the reward (``plant.step_row``)."""
    delta_max: float = 10.0
    velocity_scale_m_s: float = 0.5
    pressure_scale_pa: float = 1e7
    accel_scale_m_s2: float = 5.0

    def cfg_array(self) -> np.ndarray:
        """The kernel's shared configuration vector (layout ``plant.C_*``)."""
        p, g = self.plant, self.geometry
        y_mid = 0.5 * (p.stroke_min_m + p.stroke_max_m)
        y_half = 0.5 * (p.stroke_max_m - p.stroke_min_m)
        cfg = np.array(
            [
                self.control_period_s,
                self.n_substeps,
                self.k_c_m,
                self.u_max,
                g.l5_m,
                g.l6_m,
                g.l7_m,
                g.theta_offset_rad,
                self.termination_multiple,
                *self.reward_weights[:2],
                self.reward_weights[3],
                y_mid,
                y_half,
                self.velocity_scale_m_s,
                self.pressure_scale_pa,
                self.accel_scale_m_s2,
                self.delta_max,
                self.reward_weights[2],
            ],
            dtype=np.float64,
        )
        assert cfg.size == N_CFG
        return cfg

    def observation_bounds(self) -> np.ndarray:
        """(2, 8) low/high of the observation box, in normalised units."""
        p = self.plant
        p_hi = 1.05 * p.relief_pressure_pa / self.pressure_scale_pa + 0.5
        hi = np.array([1.0, 10.0, p_hi, p_hi, 1.0, 10.0, 10.0, self.termination_multiple + 10.0])
        lo = -hi
        lo[2] = lo[3] = 0.0
        return np.stack([lo, hi])


def _paper_templates(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sig = np.zeros((N_SIGNALS, SIGNAL_WIDTH))
    sig[0] = paper_reference().to_row()
    dist = paper_disturbances()
    for j, name in enumerate(DISTURBANCE_NAMES):
        sig[1 + j] = dist[name].to_row()
    return cfg.plant.to_array(), sig, paper_faults().to_array()


@nb.njit(cache=True, inline="always")
def _draw_row(i, plant, sig, faults, keys, base_keys, episodes, kind, rc, t_plant, t_sig, t_faults):  # pragma: no cover
    keys[i] = mix64(base_keys[i] ^ mix64(np.uint64(episodes[i])))
    plant[i] = t_plant
    sig[i] = t_sig
    faults[i] = t_faults
    if kind == 1:
        draw_random(plant[i], sig[i], faults[i], rc, keys[i])


@nb.njit(cache=True, inline="always")
def _init_row(i, x, k, plant, sig, faults, cfg, bound, obs, info):  # pragma: no cover
    k[i] = 0
    initial_state_on_reference(x[i], plant[i], sig[i], cfg)
    h, d = fault_values(faults[i], 0.0, cfg[C_DELTA_MAX])
    observe_row(i, x, k, sig, cfg, bound, obs, info, 0.0, 0.0, h, d, False)


@nb.njit(cache=True)
def reset_rows(
    mask, x, k, plant, sig, faults, keys, base_keys, episodes, kind, rc, tp, ts, tf, cfg, bound, obs, info
):  # pragma: no cover
    """Draw and initialise every env with ``mask[i]``."""
    for i in range(x.shape[0]):
        if mask[i]:
            _draw_row(i, plant, sig, faults, keys, base_keys, episodes, kind, rc, tp, ts, tf)
            _init_row(i, x, k, plant, sig, faults, cfg, bound, obs, info)


@nb.njit(cache=True)
def init_rows(mask, x, k, plant, sig, faults, cfg, bound, obs, info):  # pragma: no cover
    """Re-initialise the state of masked envs from their (possibly pinned) rows."""
    for i in range(x.shape[0]):
        if mask[i]:
            _init_row(i, x, k, plant, sig, faults, cfg, bound, obs, info)


@nb.njit(cache=True)
def observe_rows(mask, x, k, faults, sig, cfg, bound, obs, info):  # pragma: no cover
    """Recompute observation and info of masked envs from their current state."""
    for i in range(x.shape[0]):
        if mask[i]:
            h, d = fault_values(faults[i], k[i] * cfg[0], cfg[C_DELTA_MAX])
            observe_row(i, x, k, sig, cfg, bound, obs, info, 0.0, 0.0, h, d, False)


def _compile(fn, parallel: bool):
    """Njit ``fn`` serial or threaded; distinct names keep numba's on-disk caches apart."""
    fn.__qualname__ = fn.__name__ = f"{fn.__name__}_{'parallel' if parallel else 'serial'}"
    return nb.njit(cache=True, parallel=parallel)(fn)


def _make_step_all(parallel: bool):
    def step_all(x, k, plant, sig, faults, keys, cfg, bound, action, obs, reward, terminated, info):  # pragma: no cover
        for i in nb.prange(x.shape[0]):
            step_row(i, x, k, plant, sig, faults, keys, cfg, bound, action, obs, reward, terminated, info)

    return _compile(step_all, parallel)


def _make_autoreset_step(parallel: bool):
    def autoreset_step(
        pending, x, k, plant, sig, faults, keys, base_keys, episodes, kind, rc, tp, ts, tf, cfg, bound, action, obs,
        reward, terminated, info,
    ):  # pragma: no cover  # fmt: skip
        for i in nb.prange(x.shape[0]):
            if pending[i]:
                episodes[i] += 1
                _draw_row(i, plant, sig, faults, keys, base_keys, episodes, kind, rc, tp, ts, tf)
                _init_row(i, x, k, plant, sig, faults, cfg, bound, obs, info)
                reward[i] = 0.0
                terminated[i] = False
            else:
                step_row(i, x, k, plant, sig, faults, keys, cfg, bound, action, obs, reward, terminated, info)

    return _compile(autoreset_step, parallel)


step_all = _make_step_all(False)
step_all_parallel = _make_step_all(True)
autoreset_step = _make_autoreset_step(False)
autoreset_step_parallel = _make_autoreset_step(True)

#: Batches at least this large use the threaded kernels.
PARALLEL_THRESHOLD = 256


def seed_to_base_key(rng: np.random.Generator) -> np.uint64:
    """Draw an env's 64-bit base key from its ``np_random``."""
    return np.uint64(rng.integers(0, 2**63, dtype=np.int64))


class ConfigView:
    """Read-only views of an env's :class:`EnvConfig` (shared by the single, vector and SB3 envs)."""

    config: EnvConfig

    @property
    def nominal_params(self) -> PlantParams:
        """The nominal plant (Table 1 with corrections): what a model-based controller knows."""
        return self.config.plant

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.config.control_period_s

    @property
    def k_c(self) -> float:
        """Tracking-error bound k_c [m]."""
        return self.config.k_c_m


class Batch:
    """Per-env arrays for ``n`` envs and the compiled calls over them."""

    def __init__(self, n: int, config: EnvConfig) -> None:
        self.n = n
        self.config = config
        self.kind = SCENARIOS.index(config.scenario)
        self.cfg = config.cfg_array()
        self.bound = config.observation_bounds()
        self.rc = config.random_config.to_array()
        self.t_plant, self.t_sig, self.t_faults = _paper_templates(config)
        self.x = np.zeros((n, 4))
        self.k = np.zeros(n, dtype=np.int64)
        self.plant = np.tile(self.t_plant, (n, 1))
        self.sig = np.tile(self.t_sig, (n, 1, 1))
        self.faults = np.tile(self.t_faults, (n, 1, 1, 1))
        self.keys = np.zeros(n, dtype=np.uint64)
        self.base_keys = np.zeros(n, dtype=np.uint64)
        self.episodes = np.zeros(n, dtype=np.int64)
        self.obs = np.zeros((n, len(OBS_FIELDS)), dtype=np.float32)
        self.reward = np.zeros(n)
        self.terminated = np.zeros(n, dtype=bool)
        self.info = np.zeros((n, N_INFO))
        self._parallel = n >= PARALLEL_THRESHOLD

    def begin_episode(self, i: int, rng: np.random.Generator | None) -> None:
        """Prepare env ``i``'s next episode key: a new base key from ``rng``, else the next episode."""
        if rng is not None:
            self.base_keys[i] = seed_to_base_key(rng)
            self.episodes[i] = 0
        else:
            self.episodes[i] += 1

    def reset(self, mask: np.ndarray) -> None:
        """Draw a new episode for each masked env (its key from base key and counter)."""
        reset_rows(
            mask, self.x, self.k, self.plant, self.sig, self.faults, self.keys, self.base_keys, self.episodes,
            self.kind, self.rc, self.t_plant, self.t_sig, self.t_faults, self.cfg, self.bound, self.obs, self.info,
        )  # fmt: skip

    def reinitialise(self, mask: np.ndarray) -> None:
        """Recompute the initial state after rows were pinned by reset options."""
        init_rows(mask, self.x, self.k, self.plant, self.sig, self.faults, self.cfg, self.bound, self.obs, self.info)

    def observe(self, mask: np.ndarray) -> None:
        """Recompute observation and info from the current state (after pinning the state)."""
        observe_rows(mask, self.x, self.k, self.faults, self.sig, self.cfg, self.bound, self.obs, self.info)

    def step(self, action: np.ndarray) -> None:
        """Step every env by one control period; ``action`` is (n,) float64, finite."""
        fn = step_all_parallel if self._parallel else step_all
        fn(
            self.x, self.k, self.plant, self.sig, self.faults, self.keys, self.cfg, self.bound,
            action, self.obs, self.reward, self.terminated, self.info,
        )  # fmt: skip

    def autoreset_step(self, pending: np.ndarray, action: np.ndarray) -> None:
        """Reset the ``pending`` envs (next episode) and step all others, in one call."""
        fn = autoreset_step_parallel if self._parallel else autoreset_step
        fn(
            pending, self.x, self.k, self.plant, self.sig, self.faults, self.keys, self.base_keys, self.episodes,
            self.kind, self.rc, self.t_plant, self.t_sig, self.t_faults, self.cfg, self.bound,
            action, self.obs, self.reward, self.terminated, self.info,
        )  # fmt: skip

    def check_finite(self) -> None:
        """Raise if the integrator produced a non-finite state (never observed; a loud guard)."""
        if self.info[:, -1].any():
            bad = np.flatnonzero(self.info[:, -1])
            raise RuntimeError(f"non-finite plant state in env(s) {bad.tolist()}: please report this as a bug")
