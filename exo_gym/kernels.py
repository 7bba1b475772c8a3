"""The compiled core of the batch engine: the per-env records and the loops over them.

Per-env data live in named records (:class:`Batch`): the kernels read
``b.plant[i].bulk_modulus_pa``, never a column number. ``*_row`` functions do one env
(observe, draw a new episode, start it, step it); every batch loop is a serial
``*_rows(lo, hi, ...)`` with a threaded twin, paired in a :class:`~exo_gym._jit.BatchKernel`
(:data:`_step_all`, :data:`_chain_step_all`, :data:`_reset_all`, :data:`_ideal_reset_all`); the
stepping loop comes in a full and a chain variant (:func:`_stepping_loop`) and an ideal one
(:func:`_ideal_step_rows`, in passes over lanes of envs that the compiler vectorises) and does
the autoreset. :func:`_paper_templates`
builds what a reset copies before it draws. The episode plumbing around these loops is
:class:`exo_gym.engine.Engine`.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from exo_gym._jit import BatchKernel
from exo_gym.config import EnvConfig
from exo_gym.disturbances import DISTURBANCE_NAMES, SIGNAL_BANK_DTYPE, paper_disturbances
from exo_gym.faults import FAULT_DTYPE, fault_values, leak_growth, paper_faults, valve_stuck
from exo_gym.params import (
    ACTUATION_DTYPE,
    LIMB_DTYPE,
    MAX_INPUT_DELAY_STEPS,
    MAX_OBSERVATION_DELAY_STEPS,
    PLANT_DTYPE,
    SENSING_DTYPE,
    ActuationParams,
    LimbParams,
    SensingParams,
)
from exo_gym.plant import (
    integrate_period,
    integrate_period_chain,
    project,
    rk4_substep,
    stage_loads,
    start_period_loads,
    valve_law_flows,
)
from exo_gym.records import struct_dtype
from exo_gym.references import paper_reference
from exo_gym.rng import STEP_STREAM, mix64, uniform
from exo_gym.scenarios import draw_random, initial_state_on_reference
from exo_gym.sensing import delayed_command, measure
from exo_gym.signals import N_SINES, SIGNAL_WIDTH, rotated_term
from exo_gym.task import INFO_BOOL, INFO_FIELDS, INFO_INT, INFO_REAL, assess, is_terminal, reward_of, write_observation
from exo_gym.tiers import TIERS, draw_tier

__all__ = ["STATE_DTYPE", "TEMPLATE_FIELDS", "Batch", "InfoColumns", "SameStep", "lane_size", "mark_ends"]

#: Per-env dynamic state: plant, valve, command buffer, sensing filters and buffers. The
#: fields every step reads (plant state, valve, the path flag ``chain``) come first, in one
#: cache line; the chain's buffers follow.
STATE_DTYPE = struct_dtype(
    {
        "y_m": float,
        "v_m_s": float,
        "p1_pa": float,
        "p2_pa": float,
        "valve": float,
        "chain": float,
        "y_prev_meas": float,
        "v_est": float,
        "u_hist": (float, (MAX_INPUT_DELAY_STEPS + 1,)),
        "frozen": (float, (3,)),
        "frozen_on": (float, (3,)),
        "meas_hist": (float, (MAX_OBSERVATION_DELAY_STEPS + 1, 4)),
        "reflex": float,
        "valve_rate": float,
        "p1_lag": float,
        "p2_lag": float,
        # the load sinusoids advanced by rotation (plant.integrate_period and integrate_period_chain)
        "load_phasor": (float, (len(DISTURBANCE_NAMES), N_SINES, 4)),
        "phasor_k": float,
        "phasor_step": float,  # the chain's grid spacing of load_phasor [s] (plant.integrate_period_chain)
        # the reference's sinusoids at period ref_phasor_k, advanced by rotation (task.reference_now)
        "ref_phasor": (float, (N_SINES, 4)),
        "ref_phasor_k": float,
    }
)


class Batch(NamedTuple):
    """Every per-env array of a batch of ``n`` envs (one bundle for the kernels)."""

    state: np.ndarray  # (n,) STATE_DTYPE
    plant: np.ndarray  # (n,) PLANT_DTYPE: this episode's true plant
    act: np.ndarray  # (n,) ACTUATION_DTYPE
    sen: np.ndarray  # (n,) SENSING_DTYPE
    limb: np.ndarray  # (n,) LIMB_DTYPE
    sig: np.ndarray  # (n,) SIGNAL_BANK_DTYPE
    faults: np.ndarray  # (n,) FAULT_DTYPE
    keys: np.ndarray  # (n,) uint64 episode keys
    base_keys: np.ndarray  # (n,) uint64
    episodes: np.ndarray  # (n,) int64 episode counters
    k: np.ndarray  # (n,) int64 control periods since reset
    obs: np.ndarray  # (n, 8) float32
    meas: np.ndarray  # (n, 4) float64 sensed (y, v, P1, P2), delayed
    reward: np.ndarray  # (n,) float64
    terminated: np.ndarray  # (n,) bool
    info: np.ndarray  # (n,) INFO_DTYPE
    info_flat: np.ndarray  # (n, len(INFO_FIELDS)) float64: the same memory as ``info`` (every field is a float64)
    lanes: np.ndarray  # (lane_size(n),) float64: the ideal stepping loop's working rows, in blocks of envs


# ``Batch.lanes``: what the ideal stepping loop's vectorised pass reads and writes, in blocks of
# LANE_WIDTH envs. A block holds LANE_ROWS rows of LANE_WIDTH numbers, one row per quantity and
# one column per env (structure of arrays), so that the compiler runs 8 envs to an AVX-512
# instruction. The block's width and height are constants: every row then lies at a constant
# distance from every other, which the compiler needs to prove that the pass's stores do not
# overlap its loads (with rows a runtime length apart it does not vectorise). The rows are
# written fresh at every step, except the load signals' sinusoids: those stay from one step to
# the next (and go back into ``state.load_phasor`` at every step); the lanes take them afresh
# from the record when their period (``_L_PHK``) is not the env's, so an episode's first
# period, a reseed or records another loop advanced all start from the record.
LANE_WIDTH = 64
#: Distance [numbers] from one row of a block to the next: a few more than LANE_WIDTH, so that
#: the rows do not all fall on the same few sets of the L1 cache (a power-of-two stride does).
LANE_STRIDE = LANE_WIDTH + 8
(
    _L_Y, _L_V, _L_P1, _L_P2, _L_HIT,  # the state [m, m/s, Pa, Pa] and the end-stop flag (1.0: hit)
    _L_U, _L_QKU, _L_Q2F, _L_Q1B,  # the valve command and its flows (plant.valve_law_flows) [m^3/s]
    _L_S1, _L_S2, _L_BETA, _L_VOL1, _L_VOL2, _L_FR, _L_VM, _L_CLI, _L_M,  # the plant (plant.derivatives_of)
    _L_YMIN, _L_YMAX, _L_PCH, _L_PRL,  # the stops [m] and pressure limits [Pa] (plant.project)
    _L_A, _L_UCMD, _L_H, _L_D,  # the clipped action, the command, the fault's gain and offset
    _L_R0, _L_R1, _L_R2,  # the period's uniform draws (the leakages' random terms)
    _L_START, _, _, _,  # a substep's loads (f_ext, Qli, dle1, dle2) at its start,
    _L_MID, _, _, _,  # at mid-step
    _L_END, _, _, _,  # and at its end
    _L_NEXT, _, _, _,  # the loads the vectorised pass just took (then copied to mid-step or end)
    _L_PHK,  # the period the load sinusoids below are at (their copy of state.phasor_k)
    _L_SIG,  # the five load signals (fe, fh, Qli, dle1, dle2; state.load_phasor's order), each:
) = range(47)  # fmt: skip
#: a signal's rows: offset, random amplitude, then per sinusoid amplitude, sin, cos and step rotation (sin, cos)
_SIG_ROWS = 2 + 5 * N_SINES
LANE_ROWS = _L_SIG + len(DISTURBANCE_NAMES) * _SIG_ROWS


def lane_size(n: int) -> int:
    """Length of :attr:`Batch.lanes` for a batch of ``n`` envs (whole blocks of :data:`LANE_WIDTH`)."""
    return -(-n // LANE_WIDTH) * LANE_ROWS * LANE_STRIDE


def _row(r: int) -> np.uint64:
    return np.uint64(r * LANE_STRIDE)


# each row's offset from an env's column start, unsigned (see _lane_at)
_Y, _V, _P1, _P2, _HIT = _row(_L_Y), _row(_L_V), _row(_L_P1), _row(_L_P2), _row(_L_HIT)
_U, _QKU, _Q2F, _Q1B = _row(_L_U), _row(_L_QKU), _row(_L_Q2F), _row(_L_Q1B)
_S1, _S2, _BETA, _VOL1, _VOL2 = _row(_L_S1), _row(_L_S2), _row(_L_BETA), _row(_L_VOL1), _row(_L_VOL2)
_FR, _VM, _CLI, _M = _row(_L_FR), _row(_L_VM), _row(_L_CLI), _row(_L_M)
_YMIN, _YMAX, _PCH, _PRL = _row(_L_YMIN), _row(_L_YMAX), _row(_L_PCH), _row(_L_PRL)
_A, _UCMD, _H, _D = _row(_L_A), _row(_L_UCMD), _row(_L_H), _row(_L_D)
_R0, _R1, _R2 = _row(_L_R0), _row(_L_R1), _row(_L_R2)
# the loads (f_ext, Qli, dle1, dle2) at a substep's start, mid-step and end (numba types an
# unsigned offset times a signed integer as a float, so each has its own constant)
_S0, _S1L, _S2L, _S3 = (_row(_L_START + q) for q in range(4))
_M0, _M1, _M2, _M3 = (_row(_L_MID + q) for q in range(4))
_E0, _E1, _E2, _E3 = (_row(_L_END + q) for q in range(4))
_X0, _X1, _X2, _X3 = (_row(_L_NEXT + q) for q in range(4))
_PHK = _row(_L_PHK)
_W1, _W2, _W3, _W4 = _row(1), _row(2), _row(3), _row(4)  # the next rows of a signal's or a sinusoid's


class InfoColumns(NamedTuple):
    """One step's reported info entries as rows over the envs (Gymnasium's vector layout).

    The stepping loop fills it block by block (:func:`_write_columns`), on the thread that
    stepped the block, so a vector front end hands out its rows as they are: no
    transposition of the records on the main thread (measured in the closed loop at
    N = 1024: see ``Engine.info_arrays``).
    A bundle with zero columns asks for nothing (the single env, the SB3 VecEnv).
    """

    real: np.ndarray  # (len(INFO_REAL), n) float64
    flag: np.ndarray  # (len(INFO_BOOL), n) bool
    label: np.ndarray  # (len(INFO_INT), n) int64

    @classmethod
    def empty(cls, n: int) -> InfoColumns:
        """Fresh (uninitialised) columns for ``n`` envs."""
        return cls(
            np.empty((len(INFO_REAL), n)), np.empty((len(INFO_BOOL), n), dtype=np.bool_),
            np.empty((len(INFO_INT), n), dtype=np.int64),
        )  # fmt: skip


# Where each column's entry sits in an info record (generated from the field names).
_REAL_AT = np.array([INFO_FIELDS.index(k) for k in INFO_REAL])
_FLAG_AT = np.array([INFO_FIELDS.index(k) for k in INFO_BOOL])
_LABEL_AT = np.array([INFO_FIELDS.index(k) for k in INFO_INT])


class SameStep(NamedTuple):
    """What an SB3-style step reports besides the arrays of :class:`Batch`."""

    dones: np.ndarray  # (n,) bool: terminated or truncated
    time_limit: np.ndarray  # (n,) bool: truncated and not terminated
    terminal_obs: np.ndarray  # (dones.sum(), 8) last observations of the finished episodes
    info: np.ndarray | None  # (n,) info records of the step, before the resets


#: The fields of a reset template (see :func:`_paper_templates`).
TEMPLATE_FIELDS = ("plant", "act", "sen", "limb", "sig", "faults", "rc", "tc")


# --- compiled rows ------------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - compiled
    return min(hi, max(lo, v))


@nb.njit(cache=True, inline="always")
def _observe_row(st, inf, k, sig, sen, faults, key, c, u_cmd, u, h, d, hit, first, full):  # pragma: no cover
    """Fill an env's info record ``inf`` at period k; return (|e| / k_c, sensed, ref).

    ``sensed`` is the reading (y [m], dy/dt [m/s], P1 [Pa], P2 [Pa]) and ``ref`` the reference
    (y_ref [m], dy_ref [m/s], ddy_ref [m/s^2]), which :func:`_store_observation` writes into the
    env's rows. ``full`` is a compile-time constant: ``True`` in the loops that may meet an env on
    the realistic chain (the sensor model), ``False`` in the ideal ones (see
    :func:`_stepping_loop` for why it takes records, not the batch).
    """
    t = k * c.dt_s
    y_ref, dy_ref, ddy_ref, z = assess(st, k, t, sig, c, inf)
    inf.u_cmd = u_cmd
    inf.u = u
    inf.fault_h = h
    inf.fault_delta = d
    inf.hit_stop = 1.0 if hit else 0.0
    if full and st.chain != 0.0:
        # ``first`` is a compile-time constant here; as a float64 it does not make numba compile
        # :func:`measure` once per constant (it is a called function, compiled once)
        first_f = 1.0 if first else 0.0
        ys, vs, p1s, p2s, lp, la, lb = measure(st, sen, faults, t, k, key, c.dt_s, first_f != 0.0, c)
        inf.sensor_fault_position = lp
        inf.sensor_fault_pressure_bore = la
        inf.sensor_fault_pressure_rod = lb
    else:
        ys, vs, p1s, p2s = st.y_m, st.v_m_s, st.p1_pa, st.p2_pa
    inf.y_p_measured = ys
    return z, (ys, vs, p1s, p2s), (y_ref, dy_ref, ddy_ref)


@nb.njit(cache=True, inline="always")
def _store_observation(meas, obs, sensed, ref, c):  # pragma: no cover - compiled
    """Write an env's reading into its sensed row ``meas`` and its observation row ``obs``.

    The loops take the two row views here, after the env's called functions (the chain's
    integrator, the sensor model): a view that lives across such a call keeps an atomic
    reference-count pair per env, which the threads of a threaded loop contend for.
    """
    meas[0], meas[1], meas[2], meas[3] = sensed
    write_observation(obs, meas, ref[0], ref[1], ref[2], c)


@nb.njit(cache=True, inline="always")
def _observe_now(st, inf, k, sig, sen, faults, key, c, full):  # pragma: no cover - compiled
    """Fill an env's info at period k without a step (reset, pinned state); return (sensed, ref).

    ``full`` is a compile-time constant: ``False`` for an env off the chain (``state.chain ==
    0``), whose observation needs no sensor model (so none is compiled).
    """
    h, d = fault_values(faults, k * c.dt_s, c.delta_max)
    _, sensed, ref = _observe_row(st, inf, k, sig, sen, faults, key, c, 0.0, 0.0, h, d, False, True, full)
    return sensed, ref


@nb.njit(cache=True, inline="always")
def _draw_row(t, key, plant, act, sen, limb, sig, faults, st, c, full):  # pragma: no cover - compiled
    """Draw an env's episode from its ``key`` into its records, which hold copies of the templates ``t``.

    ``full`` as in :func:`_observe_row`: the ideal variant (``full`` a constant ``False``,
    for configurations without a tier) has no tier draw; such a configuration's ``tier_draw``
    is 0, so both variants write the same.
    """
    if c.random_draw != 0.0:
        draw_random(plant, sig, faults, t.rc, key)
    if full:
        if c.tier_draw != 0.0:
            draw_tier(plant, act, sen, limb, faults, t.tc, key)
    st.chain = c.tier_draw


@nb.njit(cache=True, inline="always")
def _start_row(st, plant, limb, sig, inf, c):  # pragma: no cover - compiled
    """An env's state on the reference and its buffers empty (the part of a start before the first observation)."""
    initial_state_on_reference(st, plant, limb, sig, c)
    st.valve = 0.0
    st.valve_rate = 0.0
    st.u_hist[:] = 0.0
    st.v_est = st.v_m_s
    st.reflex = 0.0
    inf.fault_valve_stuck = 0.0
    inf.fault_leak_growth = 0.0
    inf.sensor_fault_position = 0.0
    inf.sensor_fault_pressure_bore = 0.0
    inf.sensor_fault_pressure_rod = 0.0


@nb.njit(cache=True, inline="always")
def _chain_period(st, act, plant, limb, sig, inf, f, c, k, t0, dt, nsub, u_cmd, h, d, r0, r1, r2):  # pragma: no cover
    """An env's period on the realistic chain (command delay, valve, limb, v1 effects); return (u, hit)."""
    u = h * delayed_command(st, act, u_cmd, k) + d
    stuck = valve_stuck(f, t0)
    extra = leak_growth(f, t0)
    hit = integrate_period_chain(
        st, k, t0, dt, nsub, u, stuck, extra, plant, act, limb, sig, c, r0, r1, r2, c.exact_sines != 0.0
    )
    inf.fault_valve_stuck = 1.0 if stuck else 0.0
    inf.fault_leak_growth = extra
    return u, hit


@nb.njit(cache=True, error_model="numpy")
def _write_columns(lo, hi, info_flat, cols):  # pragma: no cover - compiled
    """Copy the reported info entries of envs lo..hi-1 into ``cols`` (if it has columns).

    A called function (once per block of envs, so free at run time): inlined into the
    stepping loops it cost their first compilation about a third (16.5 s against 26.8 s
    for the ideal loop, one core).

    Entry by entry over the block's envs, after the block is stepped: each column is
    written in one sequential run. The indices are unsigned, because numba checks a signed
    index for a negative value (15 instructions an entry instead of 5), and the column
    loops' trip counts come from ``cols``, so that LLVM does not unroll them into 22 copies
    (about 2.3 G instructions of a tier's first compilation). Measured on one thread at
    N = 1024, called from a compiled loop as the stepping loops call it, alternating: 28-30 ns
    per env against 32-37 with signed indices; 30-95 written env by env (23 interleaved
    store streams).
    """
    if cols.real.shape[1] == 0:
        return
    lo, hi = np.uint64(lo), np.uint64(hi)  # unsigned indices: numba checks signed ones for a negative value
    for j in range(min(cols.real.shape[0], _REAL_AT.shape[0])):  # a trip count LLVM does not unroll
        out, at = cols.real[j], _REAL_AT[j]
        for i in range(lo, hi):
            out[i] = info_flat[i, at]
    for j in range(min(cols.flag.shape[0], _FLAG_AT.shape[0])):  # a trip count LLVM does not unroll
        out, at = cols.flag[j], _FLAG_AT[j]
        for i in range(lo, hi):
            out[i] = info_flat[i, at] != 0.0
    for j in range(min(cols.label.shape[0], _LABEL_AT.shape[0])):  # a trip count LLVM does not unroll
        out, at = cols.label[j], _LABEL_AT[j]
        for i in range(lo, hi):
            out[i] = int(info_flat[i, at])


@nb.njit(cache=True, error_model="numpy")
def mark_ends(k, limit, terminated, truncated, ended):  # pragma: no cover - compiled
    """``truncated = k >= limit`` and ``ended = terminated | truncated``, in one pass over the envs.

    Two numpy calls on the main thread right after the threaded stepping loop took 6-11 us of a
    vector env's step at N = 1024, this pass 2-3 us (measured alternately in one process).
    """
    for i in range(k.shape[0]):
        trunc = k[i] >= limit
        truncated[i] = trunc
        ended[i] = terminated[i] or trunc


@nb.njit(cache=True, inline="always")
def _period_command(k, action, f, key, c):  # pragma: no cover - compiled
    """A period's start t0 [s], clipped action, command, fault gain and offset, and its three uniform draws."""
    t0 = k * c.dt_s
    a = _clip(action, -1.0, 1.0)
    h, d = fault_values(f, t0, c.delta_max)
    base = STEP_STREAM + 3 * k
    return t0, a, c.u_max * a, h, d, uniform(key, base), uniform(key, base + 1), uniform(key, base + 2)


# --- compiled loops -----------------------------------------------------------------------------
# Each batch loop is a serial ``*_rows(lo, hi, ...)`` and a threaded twin that runs it on chunks.
#
# Compile time. numba's IR inliner (``inline="always"``) re-types and copies a callee at each
# call site, and each compiled function costs 0.5-1 s on its own, so the code is cut into as
# few compiled functions as share work. The stepping loops inline the hot path of their
# variant. The reset path of a start (draw, state, first observation) is inlined into the two
# reset loops (:func:`_reset_rows`, :func:`_ideal_reset_rows`), which the stepping loops call
# for an autoreset, one env at a time. Called functions, compiled once and shared: the draws
# (``draw_random``, ``draw_tier`` and their helpers), the chain's integrator
# (``integrate_period_chain``, whose RK4 stages are one loop) and the sensor model
# (``measure``). A configuration without a tier compiles neither the tier's draws nor the
# sensor model (the ideal reset loop), a tier's configuration not the ideal integrator (the
# chain's stepping loop). Results are the same bit for bit in every variant (the golden
# trajectories, v1 tiers included); ``benchmarks/cold_start.py`` measures the first use.
#
# Run time. Every loop writes its env's code in its own body and passes the inlined helpers an
# env's records (``b.state[i]``, ...), never the batch ``b`` (a tuple of arrays) and never a
# row view (``b.obs[i]``) that lives across a called function: numba keeps an atomic
# reference-count pair per env for each such argument, which the two threads of a threaded
# loop contend for. The loops hold none (``tests/exo_gym/test_vector.py`` checks).
def _stepping_loop(full: bool, chain_only: bool):
    """The serial stepping loop of one variant, one env at a time: every env of ``lo..hi-1`` one period on.

    ``full`` and ``chain_only`` are constants of the compiled loop (closure variables, so
    numba removes the branches they decide): ``full`` in the loops that may meet an env on
    the realistic chain (``state.chain != 0``); ``chain_only`` (with ``full``) in the loop of a
    tier's configuration, where every env is on the chain, so the ideal integrator is not
    compiled. Neither: the ideal plant one env at a time, the small batches' loop (the single
    env's: it compiles in half the time of :func:`_ideal_step_rows`, which a batch of
    :data:`LANES_FROM` envs or more steps in). A row runs the same arithmetic in every loop
    that may meet it, so they agree bit for bit.

    The loop also does the Gymnasium NEXT_STEP autoreset: an env with ``pending[i]`` starts
    its next episode through the reset loop of its variant instead of stepping (a plain step
    passes no pending env). Actions are finite. The period's code is written here, in the
    loop's own body, and the inlined helpers it calls take an env's records, never the batch
    ``b`` (a tuple of arrays): the same code in an inlined function taking the batch ran the
    ideal step 25-30 % slower, and the observation's helper taking it cost another 20-25 % (one
    thread, N = 1024, alternating in one process). See also "Run time" above.
    """

    def rows(lo, hi, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
        c = cfg[0]
        dt = c.dt_s
        nsub = int(c.n_substeps)
        exact = c.exact_sines != 0.0
        bad = 0
        for i in range(lo, hi):
            if pending[i]:
                b.episodes[i] += 1
                if full:
                    _reset_rows(i, i + 1, pending, b, tpl, cfg)
                else:
                    _ideal_reset_rows(i, i + 1, pending, b, tpl, cfg)
                b.reward[i] = 0.0
                b.terminated[i] = False
                continue
            k = b.k[i]
            f = b.faults[i]
            st = b.state[i]
            key = b.keys[i]
            t0, a, u_cmd, h, d, r0, r1, r2 = _period_command(k, action[i], f, key, c)
            # chain_only and full are constants: the chain loop keeps only the first branch, the
            # ideal one only the second
            if chain_only or (full and st.chain != 0.0):
                u, hit = _chain_period(
                    st, b.act[i], b.plant[i], b.limb[i], b.sig[i], b.info[i], f, c, k, t0, dt, nsub, u_cmd, h, d,
                    r0, r1, r2,
                )  # fmt: skip
            else:
                u = h * u_cmd + d
                hit = integrate_period(st, k, t0, dt, nsub, u, b.plant[i], b.sig[i], r0, r1, r2, exact)
            b.k[i] += 1
            z, sensed, ref = _observe_row(
                st, b.info[i], k + 1, b.sig[i], b.sen[i], f, key, c, u_cmd, u, h, d, hit, False, full
            )
            _store_observation(b.meas[i], b.obs[i], sensed, ref, c)
            b.reward[i] = reward_of(z, a, c)
            b.terminated[i] = is_terminal(z, hit, c)
            if b.info[i].nonfinite != 0.0:
                bad += 1
        _write_columns(lo, hi, b.info_flat, cols)
        return bad

    return rows


# Three variants, distinct functions (numba's cache tells them apart by their closure variables);
# the ideal loop of a batch is :func:`_ideal_step_rows` below.
_step_rows = nb.njit(cache=True, error_model="numpy")(_stepping_loop(True, False))
_ideal_env_step_rows = nb.njit(cache=True, error_model="numpy")(_stepping_loop(False, False))
_chain_step_rows = nb.njit(cache=True, error_model="numpy")(_stepping_loop(True, True))


@nb.njit(cache=True, inline="always")
def _lane_at(i):  # pragma: no cover - compiled
    """Where env i's column starts in ``Batch.lanes``; row r of it is at ``_lane_at(i) + r * LANE_STRIDE``.

    Unsigned, so that the compiler knows an index is never negative (no wrap-around test,
    which would keep the pass from vectorising).
    """
    return np.uint64((i // LANE_WIDTH) * (LANE_ROWS * LANE_STRIDE) + i % LANE_WIDTH)


# The helpers below take the lanes array, so none has a loop or calls a function: numba would
# keep a reference count on the array for each call of a helper with one (once per env; see
# "Run time" above). They write each of a signal's N_SINES = 3 sinusoids out.
if N_SINES != 3:  # pragma: no cover - a change of signals.N_SINES must rewrite these helpers
    raise ImportError(f"exo_gym.kernels' lane helpers write 3 sinusoids a signal, signals.N_SINES is {N_SINES}")
# a signal's sinusoids' rows from the signal's first row
_T0, _T1, _T2 = (np.uint64((2 + 5 * q) * LANE_STRIDE) for q in range(N_SINES))


@nb.njit(cache=True, inline="always")
def _lane_signal_at(at, g):  # pragma: no cover - compiled
    """Where load signal g's rows start in the lanes of the env whose column starts at ``at``."""
    return at + np.uint64((_L_SIG + _SIG_ROWS * g) * LANE_STRIDE)


@nb.njit(cache=True, inline="always")
def _term_into_lanes(ln, t, a, ph, q):  # pragma: no cover - compiled
    ln[t] = a
    ln[t + _W1], ln[t + _W2], ln[t + _W3], ln[t + _W4] = ph[q, 0], ph[q, 1], ph[q, 2], ph[q, 3]


@nb.njit(cache=True, inline="always")
def _signal_into_lanes(ln, base, row, ph):  # pragma: no cover - compiled
    """A load signal's row and rotated sinusoids into its lanes' rows from ``base``."""
    ln[base], ln[base + _W1] = row[0], row[SIGNAL_WIDTH - 1]
    _term_into_lanes(ln, base + _T0, row[1], ph, 0)
    _term_into_lanes(ln, base + _T1, row[4], ph, 1)
    _term_into_lanes(ln, base + _T2, row[7], ph, 2)


@nb.njit(cache=True, error_model="numpy")
def _lanes_from_phasors(ln, at, st, sig):  # pragma: no cover - compiled
    """The env's load signals (``sig``) and their rotated sinusoids (``st.load_phasor``) into its lanes."""
    ph = st.load_phasor
    _signal_into_lanes(ln, _lane_signal_at(at, 0), sig.fe_n, ph[0])
    _signal_into_lanes(ln, _lane_signal_at(at, 1), sig.fh_n, ph[1])
    _signal_into_lanes(ln, _lane_signal_at(at, 2), sig.q_li_m3_s, ph[2])
    _signal_into_lanes(ln, _lane_signal_at(at, 3), sig.q_le1_m3_s, ph[3])
    _signal_into_lanes(ln, _lane_signal_at(at, 4), sig.q_le2_m3_s, ph[4])


@nb.njit(cache=True, inline="always")
def _signal_from_lanes(ln, base, ph):  # pragma: no cover - compiled
    """A load signal's rotated sinusoids (sin, cos) from its lanes' rows back into its record ``ph``."""
    ph[0, 0], ph[0, 1] = ln[base + _T0 + _W1], ln[base + _T0 + _W2]
    ph[1, 0], ph[1, 1] = ln[base + _T1 + _W1], ln[base + _T1 + _W2]
    ph[2, 0], ph[2, 1] = ln[base + _T2 + _W1], ln[base + _T2 + _W2]


@nb.njit(cache=True, error_model="numpy")
def _phasors_from_lanes(ln, at, st):  # pragma: no cover - compiled
    """The env's rotated sinusoids (sin, cos) from its lanes back into ``st.load_phasor``."""
    ph = st.load_phasor
    _signal_from_lanes(ln, _lane_signal_at(at, 0), ph[0])
    _signal_from_lanes(ln, _lane_signal_at(at, 1), ph[1])
    _signal_from_lanes(ln, _lane_signal_at(at, 2), ph[2])
    _signal_from_lanes(ln, _lane_signal_at(at, 3), ph[3])
    _signal_from_lanes(ln, _lane_signal_at(at, 4), ph[4])


@nb.njit(cache=True, inline="always")
def _lane_term(ln, t, s, advance):  # pragma: no cover - compiled
    """One sinusoid of a signal in the lanes (rows from ``t``): :func:`~exo_gym.signals.rotated_term`."""
    s, ln[t + _W1], ln[t + _W2] = rotated_term(s, ln[t], ln[t + _W1], ln[t + _W2], ln[t + _W3], ln[t + _W4], advance)
    return s


@nb.njit(cache=True, inline="always")
def _lane_signal(ln, at, g, r, advance):  # pragma: no cover - compiled
    """:func:`~exo_gym.signals.phasor_value` of load signal g from the env's lanes (moved there with ``advance``)."""
    base = _lane_signal_at(at, g)
    s = ln[base] + ln[base + _W1] * r
    s = _lane_term(ln, base + _T0, s, advance)
    s = _lane_term(ln, base + _T1, s, advance)
    return _lane_term(ln, base + _T2, s, advance)


@nb.njit(cache=True, error_model="numpy")
def _lane_loads_pass(ln, first, m):  # pragma: no cover - compiled
    """The loads at a substep's mid-step and end for the ``m`` columns of a block from ``first``, by rotation (vectorised).

    The five signals summed as ``plant._loads_now`` sums them (their code once). A compiled
    function of its own: the vector pass compiles apart from the stepping loop.
    """
    for s in range(2):
        for col in range(m):
            at = np.uint64(first + col)
            fa = la = lb = lc = 0.0
            for g in range(len(DISTURBANCE_NAMES)):
                r = 0.0 if g < 2 else (ln[at + _R0] if g == 2 else (ln[at + _R1] if g == 3 else ln[at + _R2]))
                x = _lane_signal(ln, at, g, r, True)
                fa = x if g == 0 else (fa + x if g == 1 else fa)  # f_ext = fe + fh
                la = x if g == 2 else la
                lb = x if g == 3 else lb
                lc = x if g == 4 else lc
            ln[at + _X0], ln[at + _X1], ln[at + _X2], ln[at + _X3] = fa, la, lb, lc
        for col in range(m):
            at = np.uint64(first + col)
            to = at + (_M0 if s == 0 else _E0)
            ln[to], ln[to + _W1], ln[to + _W2], ln[to + _W3] = (
                ln[at + _X0],
                ln[at + _X1],
                ln[at + _X2],
                ln[at + _X3],
            )


@nb.njit(cache=True, error_model="numpy")
def _lane_substep_pass(ln, first, m, hs):  # pragma: no cover - compiled
    """One RK4 substep of ``hs`` [s] and the stops for the ``m`` columns of a block from ``first`` (vectorised)."""
    for col in range(m):
        at = np.uint64(first + col)
        y, v, p1, p2 = rk4_substep(
            ln[at + _Y], ln[at + _V], ln[at + _P1], ln[at + _P2], hs, ln[at + _U], ln[at + _QKU],
            ln[at + _Q2F], ln[at + _Q1B], ln[at + _S1], ln[at + _S2], ln[at + _BETA], ln[at + _VOL1],
            ln[at + _VOL2], ln[at + _FR], ln[at + _VM], ln[at + _CLI], ln[at + _M],
            ln[at + _S0], ln[at + _S1L], ln[at + _S2L], ln[at + _S3],
            ln[at + _M0], ln[at + _M1], ln[at + _M2], ln[at + _M3],
            ln[at + _E0], ln[at + _E1], ln[at + _E2], ln[at + _E3],
        )  # fmt: skip
        y, v, p1, p2, hit = project(
            y, v, p1, p2, ln[at + _YMIN], ln[at + _YMAX], ln[at + _PCH], ln[at + _PRL], ln[at + _HIT] != 0.0
        )
        ln[at + _Y], ln[at + _V], ln[at + _P1], ln[at + _P2] = y, v, p1, p2
        ln[at + _HIT] = 1.0 if hit else 0.0
        # the next substep starts where this one ends
        ln[at + _S0], ln[at + _S1L], ln[at + _S2L], ln[at + _S3] = (
            ln[at + _E0],
            ln[at + _E1],
            ln[at + _E2],
            ln[at + _E3],
        )


@nb.njit(cache=True, error_model="numpy")
def _ideal_step_rows(lo, hi, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
    """The stepping loop of the ideal plant (no env on the chain): :func:`_stepping_loop`'s, in passes.

    The same arithmetic as the full loop's ideal rows (:func:`~exo_gym.plant.integrate_period`),
    bit for bit, in another order:

    1. per env: the autoreset, the period's command and draws; the state and what the
       integrator reads go into the env's column of ``b.lanes``;
    2. per substep: per env, the loads at the substep's stage times
       (:func:`~exo_gym.plant.stage_loads`, in the order of the stage times); then over all
       envs' columns, :func:`~exo_gym.plant.rk4_substep` and the stops
       (:func:`~exo_gym.plant.project`), code without branches or calls that the compiler
       vectorises (8 envs to an AVX-512 instruction);
    3. per env: the state back into its record, the observation, reward and termination.
    """
    c = cfg[0]
    dt = c.dt_s
    nsub = int(c.n_substeps)
    hs = dt / nsub
    exact = c.exact_sines != 0.0
    ln = b.lanes
    bad = 0
    # block by block, so that a block's lanes (LANE_ROWS x LANE_WIDTH numbers) and its envs'
    # records stay in the core's caches through the passes
    for blk in range(lo // LANE_WIDTH, (hi + LANE_WIDTH - 1) // LANE_WIDTH):
        start = max(lo, blk * LANE_WIDTH)  # the block's envs start .. stop - 1
        stop = min(hi, (blk + 1) * LANE_WIDTH)
        first = blk * (LANE_ROWS * LANE_STRIDE) + start - blk * LANE_WIDTH  # the lanes' column of env start
        for i in range(start, stop):
            if pending[i]:
                b.episodes[i] += 1
                _ideal_reset_rows(i, i + 1, pending, b, tpl, cfg)
                continue
            at = _lane_at(i)
            st = b.state[i]
            pl = b.plant[i]
            k = b.k[i]
            t0, a, u_cmd, h, d, r0, r1, r2 = _period_command(k, action[i], b.faults[i], b.keys[i], c)
            u = h * u_cmd + d
            q_ku, q2f, q1b, _ = valve_law_flows(u, pl)
            ln[at + _Y], ln[at + _V], ln[at + _P1], ln[at + _P2] = st.y_m, st.v_m_s, st.p1_pa, st.p2_pa
            ln[at + _HIT] = 0.0
            ln[at + _U], ln[at + _QKU], ln[at + _Q2F], ln[at + _Q1B] = u, q_ku, q2f, q1b
            ln[at + _S1], ln[at + _S2], ln[at + _BETA] = pl.area_bore_m2, pl.area_rod_m2, pl.bulk_modulus_pa
            ln[at + _VOL1], ln[at + _VOL2], ln[at + _FR] = pl.volume_bore_m3, pl.volume_rod_m3, pl.friction_n_s_per_m
            ln[at + _VM], ln[at + _CLI], ln[at + _M] = pl.valve_model, pl.internal_leak_coeff_m3_per_s_pa, pl.mass_kg
            ln[at + _YMIN], ln[at + _YMAX] = pl.stroke_min_m, pl.stroke_max_m
            ln[at + _PCH], ln[at + _PRL] = pl.charge_pressure_pa, pl.relief_pressure_pa
            ln[at + _A], ln[at + _UCMD], ln[at + _H], ln[at + _D] = a, u_cmd, h, d
            ln[at + _R0], ln[at + _R1], ln[at + _R2] = r0, r1, r2
            if not exact:
                # the load sinusoids: seeded as plant.start_period_loads says, into the record; the
                # lanes take them from it when they are not at period k (a first step, a reseed)
                seeded = start_period_loads(st, b.sig[i], k, t0, hs, exact)
                if seeded or ln[at + _PHK] != k:
                    _lanes_from_phasors(ln, at, st, b.sig[i])
        for j in range(nsub):
            if exact or j == 0:  # by sin (every stage time), or the period's start: one env at a time
                # with exact every load is sin at its stage time; without, only the period's start
                # is taken here (no rotation: from the record's sinusoids, which the lanes' equal)
                # and the vectorised pass below rotates the lanes' sinusoids on for the others
                for i in range(start, stop):
                    if pending[i]:
                        continue
                    at = _lane_at(i)
                    t0 = b.k[i] * dt
                    for s in range(0 if j == 0 else 2 * j + 1, 2 * j + 3 if exact else 1):
                        fa, la, lb, lc = stage_loads(
                            b.sig[i], b.state[i].load_phasor, t0, hs, s, ln[at + _R0], ln[at + _R1], ln[at + _R2], exact
                        )
                        if s == 2 * j:
                            ln[at + _S0], ln[at + _S1L], ln[at + _S2L], ln[at + _S3] = fa, la, lb, lc
                        elif s == 2 * j + 1:
                            ln[at + _M0], ln[at + _M1], ln[at + _M2], ln[at + _M3] = fa, la, lb, lc
                        else:
                            ln[at + _E0], ln[at + _E1], ln[at + _E2], ln[at + _E3] = fa, la, lb, lc
            if not exact:  # mid-step and end by rotation, over the block's columns
                _lane_loads_pass(ln, first, stop - start)
            _lane_substep_pass(ln, first, stop - start, hs)
        for i in range(start, stop):
            if pending[i]:  # started its next episode in the first pass
                b.reward[i] = 0.0
                b.terminated[i] = False
                continue
            at = _lane_at(i)
            st = b.state[i]
            k = b.k[i]
            u = ln[at + _U]
            hit = ln[at + _HIT] != 0.0
            st.y_m, st.v_m_s, st.p1_pa, st.p2_pa = ln[at + _Y], ln[at + _V], ln[at + _P1], ln[at + _P2]
            st.valve = u
            if exact:
                st.phasor_k = -1.0
            else:
                _phasors_from_lanes(ln, at, st)
                st.phasor_k = ln[at + _PHK] = k + 1
            b.k[i] += 1
            z, sensed, ref = _observe_row(
                st, b.info[i], k + 1, b.sig[i], b.sen[i], b.faults[i], b.keys[i], c, ln[at + _UCMD], u, ln[at + _H],
                ln[at + _D], hit, False, False,
            )  # fmt: skip
            _store_observation(b.meas[i], b.obs[i], sensed, ref, c)
            b.reward[i] = reward_of(z, ln[at + _A], c)
            b.terminated[i] = is_terminal(z, hit, c)
            if b.info[i].nonfinite != 0.0:
                bad += 1
    _write_columns(lo, hi, b.info_flat, cols)
    return bad


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _step_threaded(n, chunks, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
    bad = 0
    for j in nb.prange(chunks):
        bad += _step_rows(j * n // chunks, (j + 1) * n // chunks, pending, b, tpl, cfg, action, cols)
    return bad


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _ideal_step_threaded(n, chunks, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
    bad = 0
    for j in nb.prange(chunks):
        bad += _ideal_step_rows(j * n // chunks, (j + 1) * n // chunks, pending, b, tpl, cfg, action, cols)
    return bad


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _chain_step_threaded(n, chunks, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
    bad = 0
    for j in nb.prange(chunks):
        bad += _chain_step_rows(j * n // chunks, (j + 1) * n // chunks, pending, b, tpl, cfg, action, cols)
    return bad


def _reset_loop(full: bool):
    """The serial reset loop of one variant: every env of ``lo..hi-1`` with ``mask[i]`` starts its next episode.

    A start draws the episode from the env's key and episode counter, puts the state on the
    reference and takes the first observation. ``full`` as in :func:`_observe_row`: the
    ideal variant, for a configuration without a tier (``tier_draw == 0``, every env off the
    chain), writes the same bit for bit without the tier's draws and the sensor model, so a
    first env on the ideal plant compiles neither (measured: ``benchmarks/cold_start.py``).
    """

    def rows(lo, hi, mask, b, tpl, cfg):  # pragma: no cover - compiled
        c = cfg[0]
        t = tpl[0]
        for i in range(lo, hi):
            if mask[i]:
                key = mix64(b.base_keys[i] ^ mix64(np.uint64(b.episodes[i])))
                b.keys[i] = key
                b.plant[i] = t.plant
                b.act[i] = t.act
                b.sen[i] = t.sen
                b.limb[i] = t.limb
                b.sig[i] = t.sig
                b.faults[i] = t.faults
                st, inf = b.state[i], b.info[i]
                _draw_row(t, key, b.plant[i], b.act[i], b.sen[i], b.limb[i], b.sig[i], b.faults[i], st, c, full)
                b.k[i] = 0
                _start_row(st, b.plant[i], b.limb[i], b.sig[i], inf, c)
                sensed, ref = _observe_now(st, inf, b.k[i], b.sig[i], b.sen[i], b.faults[i], key, c, full)
                _store_observation(b.meas[i], b.obs[i], sensed, ref, c)

    return rows


_reset_rows = nb.njit(cache=True, error_model="numpy")(_reset_loop(True))
_ideal_reset_rows = nb.njit(cache=True, error_model="numpy")(_reset_loop(False))


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _reset_threaded(n, chunks, mask, b, tpl, cfg):  # pragma: no cover - compiled
    for j in nb.prange(chunks):
        _reset_rows(j * n // chunks, (j + 1) * n // chunks, mask, b, tpl, cfg)


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _ideal_reset_threaded(n, chunks, mask, b, tpl, cfg):  # pragma: no cover - compiled
    for j in nb.prange(chunks):
        _ideal_reset_rows(j * n // chunks, (j + 1) * n // chunks, mask, b, tpl, cfg)


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _ideal_env_step_threaded(n, chunks, pending, b, tpl, cfg, action, cols):  # pragma: no cover - compiled
    bad = 0
    for j in nb.prange(chunks):
        bad += _ideal_env_step_rows(j * n // chunks, (j + 1) * n // chunks, pending, b, tpl, cfg, action, cols)
    return bad


#: Stepping loops by path: ``[True]`` may meet chain rows, ``[False]`` may not (the engine chooses).
_step_all = {True: BatchKernel(_step_rows, _step_threaded), False: BatchKernel(_ideal_step_rows, _ideal_step_threaded)}
#: The ideal stepping loop one env at a time, for batches of fewer than :data:`LANES_FROM` envs.
_ideal_env_step_all = BatchKernel(_ideal_env_step_rows, _ideal_env_step_threaded)
#: The batch sizes that the ideal loop in passes over lanes (:func:`_ideal_step_rows`) steps,
#: ``LANES_FROM <= n <= LANES_UP_TO``. Below, its vectorised passes gain little and its
#: compilation (17 G instructions more on a cold cache than the loop one env at a time) would
#: weigh on a single env's first step;
#: above, the lanes (1.1 KB an env) and the records no longer fit the L3 cache together and
#: the lanes' memory traffic costs more than the passes save (N = 8192: 0.83 x the loop one
#: env at a time, measured with benchmarks/compare.py).
LANES_FROM = 16
LANES_UP_TO = 4096
#: The stepping loop of a tier's configuration (``tier_draw != 0``: every env is on the chain).
_chain_step_all = BatchKernel(_chain_step_rows, _chain_step_threaded)
#: The reset loop of any configuration; :data:`_ideal_reset_all`, the same for a configuration without a tier.
_reset_all = BatchKernel(_reset_rows, _reset_threaded)
_ideal_reset_all = BatchKernel(_ideal_reset_rows, _ideal_reset_threaded)


@nb.njit(cache=True, error_model="numpy")
def _init_rows(mask, b, cfg):  # pragma: no cover - compiled
    c = cfg[0]
    for i in range(b.k.shape[0]):
        if mask[i]:
            st, inf = b.state[i], b.info[i]
            b.k[i] = 0
            _start_row(st, b.plant[i], b.limb[i], b.sig[i], inf, c)
            sensed, ref = _observe_now(st, inf, b.k[i], b.sig[i], b.sen[i], b.faults[i], b.keys[i], c, True)
            _store_observation(b.meas[i], b.obs[i], sensed, ref, c)


@nb.njit(cache=True, error_model="numpy")
def _observe_rows(mask, b, cfg):  # pragma: no cover - compiled
    c = cfg[0]
    for i in range(b.k.shape[0]):
        if mask[i]:
            st = b.state[i]
            sensed, ref = _observe_now(st, b.info[i], b.k[i], b.sig[i], b.sen[i], b.faults[i], b.keys[i], c, True)
            _store_observation(b.meas[i], b.obs[i], sensed, ref, c)


def _paper_templates(config: EnvConfig) -> np.ndarray:
    """What a reset copies before it draws: the paper's episode and the scenario ranges.

    One record (a (1,) structured array with the fields :data:`TEMPLATE_FIELDS`), so that
    the compiled loops take it as one argument: each array argument of a compiled call
    costs about 50 ns to unbox, which the single env pays at every step.
    """
    rc = config.random_config.to_record()
    tc = (config.tier_config or _default_tier()).to_record()
    dtypes = (
        PLANT_DTYPE,
        ACTUATION_DTYPE,
        SENSING_DTYPE,
        LIMB_DTYPE,
        SIGNAL_BANK_DTYPE,
        FAULT_DTYPE,
        rc.dtype,
        tc.dtype,
    )
    tpl = np.zeros(1, dtype=np.dtype(list(zip(TEMPLATE_FIELDS, dtypes, strict=True))))
    t = tpl[0]
    t["plant"] = config.plant.to_record()
    t["act"] = ActuationParams().to_record()
    t["sen"] = SensingParams().to_record()
    t["limb"] = LimbParams().to_record()
    t["sig"]["reference"] = paper_reference().to_row()
    for name, s in paper_disturbances().items():
        t["sig"][name] = s.to_row()
    t["faults"] = paper_faults().to_record()
    t["rc"] = rc
    t["tc"] = tc
    return tpl


def _default_tier():
    return TIERS["realistic"]
