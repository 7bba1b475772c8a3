"""The batch engine: the episode plumbing over the compiled loops, once.

:class:`Engine` is the one implementation under the three front ends, the single env
(:mod:`exo_gym.env`, a batch of one), the Gymnasium vector env (:mod:`exo_gym.vector`)
and the SB3 VecEnv (:mod:`exo_gym.sb3`). It owns seeding, episode counters, reset
options (validated before anything is written), action checks, truncation, both
autoreset conventions (Gymnasium's NEXT_STEP and SB3's same-step reset with
``terminal_observation``), info assembly and the finite-state guard. The front ends only
translate conventions. The per-env records (:class:`~exo_gym.kernels.Batch`) and the
compiled loops that step and reset them are in :mod:`exo_gym.kernels`.

Randomness. Each env has a 64-bit *base key*, drawn from a seeded generator when it is
reset with a seed, and an episode counter. Episode ``n`` of an env uses the key
``mix(base_key ^ mix(n))``; every draw of the episode is an element of that key's
counter-based stream (:mod:`exo_gym.rng`). So a seed fixes every episode bit for bit,
and sub-env ``i`` of a vector env seeded ``s`` reproduces a single env seeded ``s``
exactly, autoresets included.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from exo_gym._jit import BoundKernel
from exo_gym._validate import as_seed, validate_action_single, validate_actions, validate_actions_into
from exo_gym.config import EnvConfig
from exo_gym.kernels import (
    _FLAG_AT,
    _LABEL_AT,
    _REAL_AT,
    LANES_FROM,
    LANES_UP_TO,
    STATE_DTYPE,
    Batch,
    InfoColumns,
    SameStep,
    _chain_step_all,
    _ideal_env_step_all,
    _ideal_reset_all,
    _init_rows,
    _observe_rows,
    _paper_templates,
    _reset_all,
    _step_all,
    lane_size,
    mark_ends,
)
from exo_gym.options import RESET_OPTIONS, prepare_options
from exo_gym.task import INFO_BOOL, INFO_DTYPE, INFO_FIELDS, INFO_INT, INFO_KEYS, INFO_REAL, N_OBS

__all__ = ["STATE_DTYPE", "Batch", "Engine", "RESET_OPTIONS", "validate_action_single", "validate_actions"]

# the kernels and info_arrays view the info records as a float64 matrix: every field is one float64
assert INFO_DTYPE.itemsize == 8 * len(INFO_DTYPE.names)
assert all(INFO_DTYPE[name] == np.float64 for name in INFO_DTYPE.names)
assert INFO_FIELDS[-1] == "nonfinite" and INFO_KEYS == INFO_FIELDS[:-1]
#: Where each reported key is found in :class:`~exo_gym.kernels.InfoColumns`, in the order of INFO_KEYS.
_COLUMN_OF: tuple[tuple[str, str, int], ...] = tuple(
    (key, "flag", INFO_BOOL.index(key)) if key in INFO_BOOL
    else (key, "label", INFO_INT.index(key)) if key in INFO_INT
    else (key, "real", INFO_REAL.index(key))
    for key in INFO_KEYS
)  # fmt: skip


#: The horizon of an engine without truncation (``max_episode_steps=None``): never reached.
_NO_LIMIT = np.iinfo(np.int64).max


def _seed_rng(seed: Any) -> np.random.Generator:
    return seeding.np_random(seed)[0]


class Engine:
    """``n`` envs of one :class:`~exo_gym.config.EnvConfig` and everything that happens to them.

    Args:
        n: batch size.
        config: the validated configuration.
        max_episode_steps: truncation horizon [control periods] for the vector front
            ends, or ``None`` (the single env leaves it to Gymnasium's ``TimeLimit``).
    """

    def __init__(self, n: int, config: EnvConfig, max_episode_steps: int | None = None) -> None:
        self.n = n
        self.config = config
        self.max_episode_steps = max_episode_steps
        self.cfg = config.kernel_record()
        self.templates = _paper_templates(config)
        t = self.templates
        info = np.zeros(n, dtype=INFO_DTYPE)
        self.b = Batch(
            state=np.zeros(n, dtype=STATE_DTYPE),
            plant=np.repeat(t["plant"], n),
            act=np.repeat(t["act"], n),
            sen=np.repeat(t["sen"], n),
            limb=np.repeat(t["limb"], n),
            sig=np.repeat(t["sig"], n),
            faults=np.repeat(t["faults"], n),
            keys=np.zeros(n, dtype=np.uint64),
            base_keys=np.zeros(n, dtype=np.uint64),
            episodes=np.zeros(n, dtype=np.int64),
            k=np.zeros(n, dtype=np.int64),
            obs=np.zeros((n, N_OBS), dtype=np.float32),
            meas=np.zeros((n, 4)),
            reward=np.zeros(n),
            terminated=np.zeros(n, dtype=bool),
            info=info,
            info_flat=info.view(np.float64).reshape(n, len(INFO_FIELDS)),
            lanes=np.zeros(lane_size(n)),  # untouched (no memory used) where the loop one env at a time steps
        )
        self.started = np.zeros(n, dtype=bool)
        self.pending = np.zeros(n, dtype=bool)
        self.truncated = np.zeros(n, dtype=bool)
        self._all = np.ones(n, dtype=bool)  # the default mask; never handed out
        self._k_c = config.k_c_m
        self._actions = np.zeros(n)  # the actions of a step, in the engine's own array (the bound loops' type)
        self._steps: dict[bool | str, BoundKernel] = {}  # the stepping loops bound to this engine's arrays, by path
        self._none_pending = np.zeros(n, dtype=bool)
        self._no_columns = InfoColumns.empty(0)
        #: The info columns of the last NEXT_STEP step (fresh arrays each step), until anything else changes the envs.
        self._columns: InfoColumns | None = None
        #: Whether any env may be on the realistic chain (``state.chain != 0``): picks the
        #: full stepping loops over the ideal ones. Set at every reset; an autoreset can
        #: only set ``chain`` to the configuration's ``tier_draw``, which this includes.
        self.full = bool(self.cfg[0]["tier_draw"] != 0.0)
        self._mask_keys = tuple("_" + key for key in (*INFO_KEYS, "k_c"))
        # the reset loop: without a tier no draw puts an env on the chain, and the ideal loop
        # (no tier draws, no sensor model) writes the same bits for less compilation
        self._tier = bool(self.cfg[0]["tier_draw"] != 0.0)
        self._k_c_all = np.full(n, config.k_c_m)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the bound loops (compiled entry points); they are bound again at the next step."""
        return {**self.__dict__, "_steps": {}}

    # -- episodes ---------------------------------------------------------------------------------
    def reset(
        self,
        seeds: Sequence[int | None],
        rng: np.random.Generator,
        pins: list[tuple[str, Any]] | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Start a new episode in every env of ``mask`` (default all).

        Env ``i`` seeded ``seeds[i]`` gets a fresh base key from that seed; an unseeded
        env's first episode takes its base key from ``rng``; later unseeded resets go on
        to the env's next episode. ``pins`` are reset options already checked by
        :meth:`prepare` (the same for every env in the mask): a front end prepares them
        before it seeds, so a reset that raises changes nothing.
        """
        mask = self._all if mask is None else mask
        b = self.b
        rows = np.flatnonzero(mask)
        seeds = [as_seed(seeds[i], f"seeds[{i}]") for i in rows]  # all checked before anything is written
        self._columns = None
        for i, s in zip(rows, seeds, strict=True):
            if s is not None or not self.started[i]:
                gen = _seed_rng(s) if s is not None else rng
                b.base_keys[i] = np.uint64(gen.integers(0, 2**63, dtype=np.int64))
                b.episodes[i] = 0
            else:
                b.episodes[i] += 1
            self.started[i] = True
        (_reset_all if self._tier else _ideal_reset_all)(self.n, mask, b, self.templates, self.cfg)
        if pins:
            self._apply_options(pins, mask)
        self.full = bool(self.cfg[0]["tier_draw"] != 0.0 or (b.state["chain"] != 0.0).any())
        self.pending[mask] = False

    def prepare(self, options: Mapping[str, Any] | None) -> list[tuple[str, Any]]:
        """Check every reset option and pack it; write nothing (:func:`exo_gym.options.prepare_options`)."""
        return prepare_options(options, self.config)

    def _apply_options(self, pins: list[tuple[str, Any]], mask: np.ndarray) -> None:
        b = self.b
        chain_keys = {"actuation", "sensing", "limb"}
        x0 = None
        for name, v in pins:
            if name == "initial_state":
                x0 = v
            elif name == "plant":
                b.plant[mask] = v
            elif name == "faults":
                b.faults[mask] = v
            elif name == "actuation":
                b.act[mask] = v
            elif name == "sensing":
                b.sen[mask] = v
            elif name == "limb":
                b.limb[mask] = v
            else:  # a signal of the bank
                b.sig[name][mask] = v
        if (
            any(n in chain_keys for n, _ in pins)
            or any(n == "faults" and _uses_chain(v) for n, v in pins)
            or any(n == "plant" and _has_v1_effects(v) for n, v in pins)
        ):
            b.state["chain"][mask] = 1.0
            self.full = True
        _init_rows(mask, b, self.cfg)
        if x0 is not None:
            for j, field in enumerate(("y_m", "v_m_s", "p1_pa", "p2_pa")):
                b.state[field][mask] = x0[j]
            b.state["v_est"][mask] = x0[1]
            _observe_rows(mask, b, self.cfg)

    # -- stepping ---------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> None:
        """Step every env once (no autoreset); ``actions`` (n,) finite."""
        self._columns = None
        self._actions[:] = actions
        self._run(self._none_pending, self._no_columns)

    def step_one(self, action: float) -> None:
        """:meth:`step` for a batch of one (the single env's hot path)."""
        self._actions[0] = action
        self._run(self._none_pending, self._no_columns)

    def step_next_step(self, actions: Any) -> None:
        """Gymnasium NEXT_STEP autoreset: envs that ended at the previous step reset instead of stepping.

        ``actions`` is anything :func:`validate_actions` takes for this batch; it is checked
        here, before anything changes (``ValueError``). Also fills fresh info columns, which
        :meth:`info_arrays` then hands out.
        """
        validate_actions_into(actions, self._actions)
        self._columns = None
        cols = InfoColumns.empty(self.n)
        self._run(self.pending, cols)
        self._columns = cols
        mark_ends(self.b.k, self._horizon(), self.b.terminated, self.truncated, self.pending)

    def _run(self, pending: np.ndarray, cols: InfoColumns) -> None:
        """The stepping loop of the current path on ``self._actions``; envs in ``pending`` start their next episode instead."""
        path = "chain" if self._tier else self.full
        step = self._steps.get(path)
        if step is None:  # bound once per path: the arguments below are always of the same types
            if self._tier:
                kernel = _chain_step_all
            elif self.full:
                kernel = _step_all[True]
            else:  # a small or a very large batch steps one env at a time (kernels.LANES_FROM), the same bits
                kernel = _step_all[False] if LANES_FROM <= self.n <= LANES_UP_TO else _ideal_env_step_all
            step = self._steps[path] = kernel.bind(pending, self.b, self.templates, self.cfg, self._actions, cols)
        if step(self.n, pending, self.b, self.templates, self.cfg, self._actions, cols):
            self._end_nonfinite()

    def step_same_step(self, actions: np.ndarray, keep_info: bool = False) -> SameStep:
        """SB3 convention: step, then reset envs that ended in the same call.

        ``self.b.obs`` then holds the new episodes' first observations where ``dones``;
        the finished episodes' last observations are in the result.
        """
        self.step(actions)
        b = self.b
        dones = self.ended()
        out = SameStep(
            dones=dones,
            time_limit=self.truncated & ~b.terminated,
            terminal_obs=b.obs[dones].copy(),
            info=b.info.copy() if keep_info else None,
        )
        if dones.any():
            self.restart(dones)
        return out

    def restart(self, mask: np.ndarray) -> None:
        """Go on to the next episode of every env in ``mask`` (no new seed)."""
        self._columns = None
        self.b.episodes[mask] += 1
        (_reset_all if self._tier else _ideal_reset_all)(self.n, mask, self.b, self.templates, self.cfg)

    def ended(self) -> np.ndarray:
        """Envs whose episode ended at the last step (terminated or truncated), as a fresh array."""
        ended = np.empty(self.n, dtype=bool)
        mark_ends(self.b.k, self._horizon(), self.b.terminated, self.truncated, ended)
        return ended

    def _horizon(self) -> int:
        """The truncation horizon in steps as :func:`~exo_gym.kernels.mark_ends` takes it (none: never reached)."""
        return _NO_LIMIT if self.max_episode_steps is None else self.max_episode_steps

    def _end_nonfinite(self) -> None:
        """End the episodes whose plant state became non-finite at this step (``info.nonfinite``).

        The kernel already terminates them (their normalised error counts as inf, so the
        reward is finite: that of an error beyond the termination multiple). Here their
        observation is made finite: a NaN entry becomes 0, then every entry is clipped to
        the observation box (an infinite one lands on its bound). Runs only after a step
        that met such a state, so finite trajectories are untouched.
        """
        b, c = self.b, self.cfg[0]
        bad = b.info["nonfinite"] != 0.0
        obs = b.obs[bad]
        obs[np.isnan(obs)] = 0.0
        b.obs[bad] = np.clip(obs, c["obs_low"].astype(obs.dtype), c["obs_high"].astype(obs.dtype))
        b.terminated[bad] = True

    # -- info ---------------------------------------------------------------------------------------
    def info_dict(self, i: int) -> dict[str, Any]:
        """Env ``i``'s info as a dict of Python scalars (single env)."""
        info = dict(zip(INFO_KEYS, self.b.info[i].tolist(), strict=False))  # INFO_KEYS omits the last field, nonfinite
        for key in INFO_BOOL:
            info[key] = info[key] != 0.0
        for key in INFO_INT:
            info[key] = int(info[key])
        info["k_c"] = self._k_c
        return info

    def info_arrays(self) -> dict[str, np.ndarray]:
        """Every info entry as an array over the envs (Gymnasium's vector layout, with masks).

        After a NEXT_STEP step the rows are those the stepping loop wrote (:class:`InfoColumns`,
        fresh arrays at every step); otherwise (after a reset) the records are transposed here.
        In the closed loop at N = 1024 on 2 threads, the transposition on the main thread
        was 6.5-8 % of the step (A/B in one process; README, "Throughput").
        """
        cols = self._columns
        if cols is None:
            cols = self._transposed()
        out: dict[str, Any] = {key: getattr(cols, kind)[j] for key, kind, j in _COLUMN_OF}
        # one fresh all-True mask per call, for every key: editing it cannot reach the engine or
        # another step's info (one array per key, as Gymnasium builds them, cost the vector env
        # 9 us per step at N = 1024, about 1 %)
        mask = self._all.copy()
        for key in self._mask_keys:
            out[key] = mask
        out["k_c"] = self._k_c_all.copy()
        return out

    def _transposed(self) -> InfoColumns:
        """The current info records as columns, transposed on the main thread."""
        flat = self.b.info_flat.T
        return InfoColumns(
            flat[_REAL_AT].copy(), flat[_FLAG_AT] != 0.0, flat[_LABEL_AT].astype(np.int64),
        )  # fmt: skip


def _has_v1_effects(plant_record: np.ndarray) -> bool:
    """Whether a plant record turns on a v1 hydraulic effect (those run on the chain path only)."""
    names = ("supply_pressure_pa", "coulomb_friction_n", "breakaway_friction_n", "oil_bulk_modulus_pa",
             "hose_volume_m3", "hose_bulk_modulus_pa")  # fmt: skip
    return any(float(plant_record[k]) > 0.0 for k in names)


def _uses_chain(fault_record: np.ndarray) -> bool:
    """Whether a fault record holds any fault beyond the paper's h and delta (needs the chain path)."""
    return any(np.isfinite(fault_record[k][:, 0]).any() for k in fault_record.dtype.names[2:])
