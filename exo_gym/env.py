"""The Gymnasium environment of the EHA-driven exoskeleton knee."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from exo_gym.batch import Batch, ConfigView, EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES
from exo_gym.faults import FaultSchedule
from exo_gym.params import GeometryParams, PlantParams
from exo_gym.plant import INFO_FIELDS, OBS_FIELDS, S_REF
from exo_gym.scenarios import SCENARIOS, RandomScenarioConfig
from exo_gym.signals import Signal

__all__ = ["RESET_OPTIONS", "ExoKneeEHAEnv", "make_config", "observation_to_si"]

#: Keys accepted by ``reset(options=...)``.
RESET_OPTIONS: tuple[str, ...] = ("faults", "plant", "reference", "disturbances", "initial_state")

_INFO_BOOL = {"constraint_violated", "hit_stop"}
_INFO_KEYS = tuple(f for f in INFO_FIELDS if f != "nonfinite")
_INFO_IDX = [INFO_FIELDS.index(f) for f in _INFO_KEYS]


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def make_config(
    scenario: str = "random",
    *,
    plant: PlantParams | None = None,
    geometry: GeometryParams | None = None,
    random_config: RandomScenarioConfig | None = None,
    control_period_s: float = 5e-4,
    n_substeps: int = 2,
    k_c_m: float = 5e-4,
    u_max: float = 800.0,
    termination_multiple: float = 10.0,
    reward_weights: tuple[float, float, float, float] = (0.25, 0.25, 0.5, 0.01),
    delta_max: float = 10.0,
) -> EnvConfig:
    """Validate the constructor arguments shared by the single and the vector env."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
    plant = PlantParams() if plant is None else plant
    geometry = GeometryParams() if geometry is None else geometry
    random_config = RandomScenarioConfig() if random_config is None else random_config
    for name, value, cls in (
        ("plant", plant, PlantParams),
        ("geometry", geometry, GeometryParams),
        ("random_config", random_config, RandomScenarioConfig),
    ):
        if not isinstance(value, cls):
            raise TypeError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    control_period_s = _positive("control_period_s", control_period_s)
    if control_period_s > 0.01:
        raise ValueError(
            f"control_period_s must be at most 0.01 s (the hydraulics ring at ~93 Hz), got {control_period_s}"
        )
    if isinstance(n_substeps, bool) or not isinstance(n_substeps, (int, np.integer)) or not 1 <= n_substeps <= 1000:
        raise ValueError(f"n_substeps must be an integer in 1..1000, got {n_substeps!r}")
    k_c_m = _positive("k_c_m", k_c_m)
    u_max = _positive("u_max", u_max)
    termination_multiple = _positive("termination_multiple", termination_multiple)
    if termination_multiple < 1:
        raise ValueError(f"termination_multiple must be >= 1 (a multiple of k_c), got {termination_multiple}")
    delta_max = _positive("delta_max", delta_max)
    w = tuple(float(v) for v in reward_weights)
    if len(w) != 4 or not all(math.isfinite(v) and v >= 0 for v in w):
        raise ValueError(
            f"reward_weights must be four non-negative numbers (track, barrier, violation, effort), got {reward_weights!r}"
        )
    return EnvConfig(
        scenario=scenario,
        plant=plant,
        geometry=geometry,
        random_config=random_config,
        control_period_s=control_period_s,
        n_substeps=int(n_substeps),
        k_c_m=k_c_m,
        u_max=u_max,
        termination_multiple=termination_multiple,
        reward_weights=w,  # type: ignore[arg-type]
        delta_max=delta_max,
    )


def observation_to_si(obs: np.ndarray, config: EnvConfig) -> dict[str, np.ndarray]:
    """Convert (a batch of) observations back to SI: m, m/s, Pa, m/s^2 (error in m).

    Args:
        obs: array whose last axis is :data:`exo_gym.plant.OBS_FIELDS`.
        config: the env's configuration (``env.unwrapped.config``).
    """
    o = np.asarray(obs, dtype=np.float64)
    p = config.plant
    y_mid = 0.5 * (p.stroke_min_m + p.stroke_max_m)
    y_half = 0.5 * (p.stroke_max_m - p.stroke_min_m)
    scale = np.array(
        [
            y_half,
            config.velocity_scale_m_s,
            config.pressure_scale_pa,
            config.pressure_scale_pa,
            y_half,
            config.velocity_scale_m_s,
            config.accel_scale_m_s2,
            config.k_c_m,
        ]
    )
    shift = np.array([y_mid, 0, 0, 0, y_mid, 0, 0, 0])
    si = o * scale + shift
    return {name: si[..., j] for j, name in enumerate(OBS_FIELDS)}


class ExoKneeEHAEnv(ConfigView, gym.Env[np.ndarray, np.ndarray]):
    r"""## Description

    The knee joint of a rehabilitation exoskeleton driven by an electro-hydraulic
    actuator (EHA), after Song & Yang, *Appl. Sci.* 13(14) 8294 (2023). The valve input
    moves a double-acting cylinder whose rod turns the knee through a four-bar linkage;
    the task is to make the rod displacement ``y_p`` track a reference
    ``y_p_ref(t) = y(theta_d(t))`` within the error bound ``k_c`` while actuator faults
    (effectiveness loss ``h`` and bias ``delta``) strike, disturbances and human
    interaction forces push, and the cylinder leaks. Plant in SI, integrated by RK4
    (``n_substeps`` per control period); every deviation from the paper is listed in
    ``docs/deviations.md``.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``:

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | commanded valve input ``u_c / u_max`` | -1 | 1 | (``u_max`` = 800 valve units) |

    The applied input is ``u = h(t) u_c + delta(t)``. Finite actions outside [-1, 1] are
    clipped; NaN/inf or a wrong shape raise ``ValueError``.

    ## Observation Space

    ``Box((8,), float32)``, each entry normalised and clipped to the box (a saturated
    sensor); :func:`observation_to_si` inverts the scaling.

    | Num | Observation | Scaling | Low | High |
    |-----|-------------|---------|-----|------|
    | 0 | rod displacement ``y_p`` | ``(y - y_mid) / y_half`` of the stroke | -1 | 1 |
    | 1 | rod velocity | ``/ 0.5 m/s`` | -10 | 10 |
    | 2 | bore-chamber pressure P1 | ``/ 10 MPa`` | 0 | 2.705 |
    | 3 | rod-chamber pressure P2 | ``/ 10 MPa`` | 0 | 2.705 |
    | 4 | reference ``y_p_ref`` | as 0 | -1 | 1 |
    | 5 | reference velocity | ``/ 0.5 m/s`` | -10 | 10 |
    | 6 | reference acceleration | ``/ 5 m/s^2`` | -10 | 10 |
    | 7 | tracking error ``y_p - y_p_ref`` | ``/ k_c`` | -20 | 20 |

    True fault values and disturbances are never observed; they are in ``info``.

    ## Rewards

    With ``z = |e| / k_c``, ``m`` the termination multiple and ``a`` the clipped action:
    ``r = 1 - w_t min(z, 1) - w_b B(z) / ln(100) - w_v min((z - 1)+ / (m - 1), 1) - w_u a^2``,
    where the barrier ``B(z) = -ln(1 - min(z^2, 0.99))`` grows as the error approaches
    the bound (the paper's BLF ``ln(k_c^2 / (k_c^2 - e^2))``) and the violation term keeps
    a gradient between the bound and termination. Defaults ``(w_t, w_b, w_v, w_u) =
    (0.25, 0.25, 0.5, 0.01)``: ``r`` is 1 for perfect tracking, 0.5 at the bound, 0 at
    termination, lies in ``[-0.01, 1]``, and ending an episode early never pays.

    ## Starting State

    On the reference, moving with it, pressures balancing its acceleration (see
    ``exo_gym.scenarios``); ``reset(options={"initial_state": (y, v, P1, P2)})`` pins any
    other state, e.g. the paper's literal ``x1(0) = 8 cm`` (1.9 cm = 38 k_c off the
    reference: with the default ``termination_multiple`` it terminates at the first step).

    ## Episode End

    * Termination: ``|e| > termination_multiple * k_c`` (default 10, i.e. 5 mm), or
      the rod hits an end stop of its stroke (the knee's range of motion 55-130 deg).
    * Truncation: ``max_episode_steps`` of the registry, default 20000 steps = 10 s.

    ## Arguments

    ```python
    import gymnasium as gym
    env = gym.make("exo_gym/ExoKneeEHA-v0", scenario="paper")  # or "random" (default)
    ```

    ``scenario``, ``plant`` (:class:`~exo_gym.params.PlantParams`, the true plant's
    nominal values), ``geometry``, ``random_config``
    (:class:`~exo_gym.scenarios.RandomScenarioConfig`), ``control_period_s`` (5e-4),
    ``n_substeps`` (2), ``k_c_m`` (5e-4), ``u_max`` (800), ``termination_multiple``
    (10), ``reward_weights``, ``delta_max`` (10), ``render_mode``.

    ``reset(options=...)`` accepts :data:`RESET_OPTIONS`: ``faults``
    (:class:`~exo_gym.faults.FaultSchedule`), ``plant`` (true plant of this episode),
    ``reference`` (a :class:`~exo_gym.signals.Signal` in rad), ``disturbances`` (a
    mapping from names in :data:`exo_gym.disturbances.DISTURBANCE_NAMES` to signals),
    ``initial_state``.

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, scenario: str = "random", *, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = make_config(scenario, **kwargs)
        self.render_mode = render_mode
        self._batch = Batch(1, self.config)
        bound = self._batch.bound.astype(np.float32)
        self.observation_space = spaces.Box(bound[0], bound[1], dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self._mask = np.ones(1, dtype=bool)
        self._action = np.zeros(1)
        self._seeded = False
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; see the class docstring for ``options``."""
        super().reset(seed=seed)
        b = self._batch
        b.begin_episode(0, self.np_random if seed is not None or not self._seeded else None)
        self._seeded = True
        b.reset(self._mask)
        if options:
            apply_reset_options(b, 0, options)
        return b.obs[0].copy(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Advance one control period."""
        self._action[0] = validate_actions(action, 1, single=True)[0]
        b = self._batch
        b.step(self._action)
        if b.info[0, -1]:
            b.check_finite()
        return b.obs[0].copy(), float(b.reward[0]), bool(b.terminated[0]), False, self._info()

    def _info(self) -> dict[str, Any]:
        row = self._batch.info[0, _INFO_IDX].tolist()
        info = dict(zip(_INFO_KEYS, row, strict=True))
        for key in _INFO_BOOL:
            info[key] = bool(info[key])
        info["k_c"] = self.config.k_c_m
        return info

    def observation_to_si(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """:func:`observation_to_si` with this env's configuration."""
        return observation_to_si(obs, self.config)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an RGB image of the linkage; ``human``: show it in a window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from exo_gym.render import LinkageRenderer

        if self._renderer is None:
            self._renderer = LinkageRenderer(self.config, human=self.render_mode == "human")
        info = self._info()
        return self._renderer.draw(
            info["theta"], info["theta_ref"], info["error"], info["t"], info["fault_h"], info["fault_delta"]
        )

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def validate_actions(action: Any, n: int, *, single: bool = False) -> np.ndarray:
    """Return actions as a finite (n,) float64 array or raise ``ValueError``.

    A single env takes shape (1,); a vector env of ``n`` takes (n, 1) or (n,).
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numeric, got {action!r}") from None
    shapes = ((1,),) if single else ((n, 1), (n,))
    if a.shape not in shapes:
        raise ValueError(f"action must have shape {' or '.join(map(str, shapes))}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite (no NaN or inf), got {np.asarray(action).tolist()!r}")
    return a.reshape(n)


def apply_reset_options(b: Batch, i: int, options: Mapping[str, Any]) -> None:
    """Pin parts of env ``i``'s fresh draw as ``reset(options=...)`` asks."""
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid keys are {list(RESET_OPTIONS)}")
    if "plant" in options:
        plant = options["plant"]
        if not isinstance(plant, PlantParams):
            raise TypeError(f"options['plant'] must be a PlantParams, got {type(plant).__name__}")
        nominal = b.config.plant
        if (plant.stroke_min_m, plant.stroke_max_m) != (nominal.stroke_min_m, nominal.stroke_max_m):
            raise ValueError("options['plant'] must keep the env's stroke (the observation is scaled to it)")
        b.plant[i] = plant.to_array()
    if "faults" in options:
        faults = options["faults"]
        if not isinstance(faults, FaultSchedule):
            raise TypeError(f"options['faults'] must be a FaultSchedule, got {type(faults).__name__}")
        b.faults[i] = faults.to_array()
    if "reference" in options:
        ref = options["reference"]
        if not isinstance(ref, Signal):
            raise TypeError(f"options['reference'] must be a Signal (knee angle in rad), got {type(ref).__name__}")
        _check_reference(ref, b.config)
        b.sig[i, S_REF] = ref.to_row()
    if "disturbances" in options:
        dist = options["disturbances"]
        if not isinstance(dist, Mapping) or set(dist) - set(DISTURBANCE_NAMES):
            raise ValueError(f"options['disturbances'] must map names among {list(DISTURBANCE_NAMES)} to Signals")
        for name, sig in dist.items():
            if not isinstance(sig, Signal):
                raise TypeError(f"options['disturbances'][{name!r}] must be a Signal, got {type(sig).__name__}")
            b.sig[i, 1 + DISTURBANCE_NAMES.index(name)] = sig.to_row()
    mask = np.zeros(b.n, dtype=bool)
    mask[i] = True
    b.reinitialise(mask)
    if "initial_state" in options:
        x0 = np.asarray(options["initial_state"], dtype=np.float64)
        p = b.config.plant
        if x0.shape != (4,) or not np.isfinite(x0).all():
            raise ValueError("options['initial_state'] must be 4 finite numbers (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa])")
        if not (p.stroke_min_m <= x0[0] <= p.stroke_max_m) or x0[2] < 0 or x0[3] < 0:
            raise ValueError(
                f"options['initial_state'] must have y in [{p.stroke_min_m}, {p.stroke_max_m}] m and pressures >= 0"
            )
        b.x[i] = x0
        b.observe(mask)


def _check_reference(ref: Signal, config: EnvConfig) -> None:
    """A reference must stay strictly inside the stroke (checked on a fine grid over 20 s)."""
    from exo_gym.geometry import rod_from_angle

    t = np.linspace(0.0, 20.0, 20001)
    theta = ref(t)
    lo, hi = np.radians(55.0), np.radians(130.0)
    p = config.plant
    try:
        y = rod_from_angle(theta, config.geometry)
    except ValueError as exc:
        raise ValueError(f"options['reference'] leaves the linkage's valid range: {exc}") from None
    if theta.min() < lo or theta.max() > hi or y.min() <= p.stroke_min_m or y.max() >= p.stroke_max_m:
        raise ValueError(
            "options['reference'] must stay inside the stroke "
            f"({np.degrees(theta.min()):.1f} to {np.degrees(theta.max()):.1f} deg requested)"
        )
