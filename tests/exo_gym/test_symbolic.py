"""The CasADi model (exo_gym.symbolic) against the compiled kernel it re-states."""

from __future__ import annotations

import re
from pathlib import Path

import numba as nb
import numpy as np
import pytest

ca = pytest.importorskip("casadi", reason="exo_gym.symbolic needs casadi (pip install 'exo-gym[mpc]')")

from exo_gym.env import ExoKneeEHAEnv  # noqa: E402
from exo_gym.kernels import STATE_DTYPE  # noqa: E402
from exo_gym.params import ActuationParams  # noqa: E402
from exo_gym.plant import integrate_period, integrate_period_chain, land_gain, orifice_substeps  # noqa: E402
from exo_gym.symbolic import SymbolicModel  # noqa: E402

#: Relative agreement of one period with the kernel: a few ulps on the ideal plant (the kernel
#: advances the loads' sinusoids by rotation within the period, the model calls ``sin``;
#: measured 5.6e-16); tens of ulps on the tiers, where the kernel also takes the limb's linkage
#: by its algebraic form and the model by its cosines and sines (measured 1.04e-14 in the
#: velocity, realistic).
TOL = {"paper": 1e-14, "random": 1e-14, "realistic": 1e-13, "harsh": 1e-13}


@nb.njit(cache=True)
def _kernel(st, t0, dt, nsub, u, stuck, extra, plant, act, limb, sig, cfg, r0, r1, r2, chain):  # pragma: no cover
    if chain:
        return integrate_period_chain(
            st[0], -1, t0, dt, nsub, u, stuck, extra, plant[0], act[0], limb[0], sig[0], cfg[0], r0, r1, r2, False
        )
    # period index -1: no previous period advanced this record, so the loads are computed afresh
    return integrate_period(st[0], -1, t0, dt, nsub, u, plant[0], sig[0], r0, r1, r2, False)


def _set(p: np.ndarray, m: SymbolicModel, **values: float) -> None:
    at = {n: i for i, n in enumerate(m.param_names)}
    for k, v in values.items():
        p[at[k]] = v


@pytest.mark.parametrize("scenario", ["paper", "random", "realistic", "harsh"])
def test_one_period_matches_kernel(scenario: str) -> None:
    """1000 random (state, input, time, faults, draws) on 50 episodes' true parameters: F equals the kernel."""
    env = ExoKneeEHAEnv(scenario)
    chain = scenario in ("realistic", "harsh")
    m = SymbolicModel(env.config, chain=chain)
    eng = env._engine
    rng = np.random.default_rng(1)
    cfg = env.config
    worst = np.zeros(m.nx)
    hits = 0
    branches = set()
    for ep in range(50):
        env.reset(seed=ep)
        b = eng.b
        p0 = m.params_from_env(env)
        for _ in range(20):
            pl = b.plant[0]
            y = rng.uniform(pl["stroke_min_m"] - 1e-4, pl["stroke_max_m"] + 1e-4)
            v, p1, p2 = rng.uniform(-0.3, 0.3), rng.uniform(0.0, 22e6), rng.uniform(0.0, 22e6)
            valve, u, t0 = rng.uniform(-800, 800), rng.uniform(-800, 800), rng.uniform(0.0, 10.0)
            if rng.random() < 0.1:
                u = valve  # a target already reached: the d == 0 branch of the valve law
            h, d = rng.uniform(0.2, 1.0), rng.uniform(-10.0, 10.0)
            stuck = bool(chain and rng.random() < 0.1)
            extra = rng.uniform(0.0, 1.5e-12) if chain else 0.0
            r = rng.random(3)
            p = p0.copy()
            _set(p, m, **{"fault.h": h, "fault.delta": d, "fault.extra_cli": extra, "fault.stuck": float(stuck)})
            _set(p, m, **{"rand.li": r[0], "rand.le1": r[1], "rand.le2": r[2]})
            st = np.zeros(1, STATE_DTYPE)
            st[0]["y_m"], st[0]["v_m_s"], st[0]["p1_pa"], st[0]["p2_pa"], st[0]["valve"] = y, v, p1, p2, valve
            hit = _kernel(
                st, t0, cfg.control_period_s, cfg.n_substeps, h * u + d, stuck, extra, b.plant[0:1], b.act[0:1],
                b.limb[0:1], b.sig[0:1], eng.cfg, r[0], r[1], r[2], chain,
            )  # fmt: skip
            x = [y, v, p1, p2] + ([valve] if chain else [])
            xn, hs = m.F(x, u, t0, p)
            xn = np.asarray(xn).ravel()
            ref = np.array([st[0][k] for k in ("y_m", "v_m_s", "p1_pa", "p2_pa")] + ([st[0]["valve"]] if chain else []))
            assert bool(hs) == hit
            hits += hit
            floor = np.array([1e-3, 1e-3, 1e3, 1e3] + ([1e-3] if chain else []))
            worst = np.maximum(worst, np.abs(xn - ref) / np.maximum(np.abs(ref), floor))
            branches.add((stuck, u == valve))
    print(scenario, "worst relative deviation per state", worst)
    assert worst.max() <= TOL[scenario], worst
    assert hits > 0  # the end-stop projection was exercised
    if chain:
        assert len(branches) >= 3


def test_harsh_draws_exercise_slew_and_dead_band() -> None:
    """The harsh chain's draws have a slew limit, a dead band and a limb: the branches the test above covers."""
    env = ExoKneeEHAEnv("harsh")
    env.reset(seed=3)
    m = SymbolicModel(env.config, chain=True)
    p = dict(zip(m.param_names, m.params_from_env(env), strict=True))
    assert p["act.valve_rate_limit_fs_per_s"] > 0 and p["act.valve_deadband_frac"] > 0 and p["act.valve_tau_s"] > 0
    assert p["limb.mass_kg"] > 0 and p["limb.inertia_kg_m2"] > 0


@pytest.mark.parametrize("scenario", ["random", "harsh", "harsh-v1"])
def test_delay_buffer_reproduces_env_steps(scenario: str) -> None:
    """From the env's true state (state_from_env: spool, delay buffer, reflex), F predicts every step (privileged)."""
    env = ExoKneeEHAEnv(scenario)
    env.reset(seed=11)
    eng = env._engine
    d = int(eng.b.act[0]["input_delay_steps"])
    chain = scenario != "random"
    v1 = scenario.endswith("-v1")
    assert d > 0 or not chain
    m = SymbolicModel(env.config, chain=chain, input_delay_steps=d, v1=v1)
    rng = np.random.default_rng(0)
    worst = 0.0
    n_state = 5 if chain else 4
    for _k in range(300):
        x = m.state_from_env(env)
        p = m.params_from_env(env)
        a = np.float32(np.clip(0.05 * np.sin(_k / 20.0) + 0.02 * rng.standard_normal(), -1, 1))
        u = float(a) * env.config.u_max  # the env's action is float32
        xn = np.asarray(m.period(m.substeps(x, u, p))(x, u, eng.b.k[0] * env.dt, p)[0]).ravel()
        _, _, term, _, info = env.step(np.array([a], dtype=np.float32))
        true = m.state_from_env(env)
        worst = max(
            worst, float(np.max(np.abs(xn[:n_state] - true[:n_state]) / np.maximum(np.abs(true[:n_state]), 1e-3)))
        )
        np.testing.assert_array_equal(xn[n_state:], true[n_state:])  # the buffer (and the reflex) exactly
        assert info["u_cmd"] == u
        if term:
            break
    assert worst < 1e-12


def test_jacobians_match_finite_differences() -> None:
    env = ExoKneeEHAEnv("realistic")
    env.reset(seed=5)
    m = SymbolicModel(env.config, chain=True, input_delay_steps=2)
    p = m.params_from_env(env)
    st = env._engine.b.state[0]
    x = np.array([st["y_m"], st["v_m_s"], st["p1_pa"], st["p2_pa"], 30.0, 40.0, 50.0])
    u = 60.0
    A, B = (np.asarray(M) for M in m.dF(x, u, 0.3, p))
    assert A.shape == (7, 7) and B.shape == (7, 1)
    scale = np.array([1e-4, 1e-3, 1e4, 1e4, 1.0, 1.0, 1.0])
    for j in range(7):
        dx = np.zeros(7)
        dx[j] = scale[j] * 1e-3
        fd = (np.asarray(m.F(x + dx, u, 0.3, p)[0]) - np.asarray(m.F(x - dx, u, 0.3, p)[0])).ravel() / (2 * dx[j])
        np.testing.assert_allclose(A[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(A).max())
    fd = (np.asarray(m.F(x, u + 1e-3, 0.3, p)[0]) - np.asarray(m.F(x, u - 1e-3, 0.3, p)[0])).ravel() / 2e-3
    np.testing.assert_allclose(B[:, 0], fd, rtol=1e-4, atol=1e-9)
    # the command enters the buffer, not the valve, when delayed; the oldest entry drives the valve
    assert B[5, 0] == 1.0 and B[4, 0] == 0.0 and A[4, 6] > 0.0


def test_nominal_params_know_no_disturbance() -> None:
    m = SymbolicModel()
    p = dict(zip(m.param_names, m.nominal_params(), strict=True))
    assert all(v == 0.0 for k, v in p.items() if k.startswith("sig.") or k.startswith("rand."))
    assert p["plant.mass_kg"] == 15.0 and p["fault.h"] == 1.0
    with pytest.raises(ValueError):
        SymbolicModel(input_delay_steps=1)


def test_docs_snippet_runs() -> None:
    """The MPC of docs/symbolic.md runs as printed and keeps the rod near the reference."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "symbolic.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "docs/symbolic.md", "exec"), scope)  # noqa: S102
    assert scope["max_err"] < 5e-4  # inside k_c over the snippet's episode


@nb.njit(cache=True)
def _kernel_v1(st, t0, dt, nsub, u, stuck, extra, plant, act, limb, sig, cfg, r0, r1, r2):  # pragma: no cover
    """integrate_period_chain, and the substep count it takes (the orifice law's, as the kernel computes it)."""
    n = nsub
    if plant[0].supply_pressure_pa > 0.0:
        k = land_gain(plant[0])
        n = orifice_substeps(nsub, dt, k, max(abs(st[0].valve), abs(u)), st[0].y_m, st[0].p1_pa, st[0].p2_pa, plant[0])
    hit = integrate_period_chain(
        st[0], -1, t0, dt, nsub, u, stuck, extra, plant[0], act[0], limb[0], sig[0], cfg[0], r0, r1, r2, False
    )
    return hit, n


@pytest.mark.parametrize("scenario", ["realistic-v1", "harsh-v1"])
def test_v1_period_matches_kernel(scenario: str) -> None:
    """The v1 model (orifice flow, seal friction, air and hoses, the wearer and its reflex state) against the kernel.

    1000 random (state, input, time, faults, draws, reflex) on 50 episodes' true parameters; the
    substep count the orifice law asks for (model.substeps) is the kernel's, and F with that count
    agrees to a few ulps.
    """
    env = ExoKneeEHAEnv(scenario)
    m = SymbolicModel(env.config, chain=True, v1=True)
    eng = env._engine
    rng = np.random.default_rng(2)
    cfg = env.config
    worst = np.zeros(m.nx)
    counts: set[int] = set()
    reflexes = resist = 0
    for ep in range(50):
        env.reset(seed=ep)
        b = eng.b
        p0 = m.params_from_env(env)
        pl = b.plant[0]
        pv = dict(zip(m.param_names, p0, strict=True))
        assert (
            pv["plant.supply_pressure_pa"] > 0 and pv["plant.coulomb_friction_n"] > 0 and pv["plant.air_fraction"] > 0
        )
        for _ in range(20):
            y = rng.uniform(pl["stroke_min_m"] - 1e-4, pl["stroke_max_m"] + 1e-4)
            v = rng.choice([rng.uniform(-0.3, 0.3), rng.uniform(-0.02, 0.02)])  # the Stribeck zone too
            ps = pl["supply_pressure_pa"]
            p1, p2 = rng.uniform(0.0, 1.2 * ps), rng.uniform(0.0, 1.2 * ps)
            span = 800.0 if rng.random() < 0.2 else 100.0  # full openings: a stiff orifice law, more substeps
            valve, u = rng.uniform(-span, span), rng.uniform(-span, span)
            t0 = rng.uniform(0.0, 10.0)
            reflex = rng.uniform(-2.0, 2.0)
            h, d = rng.uniform(0.2, 1.0), rng.uniform(-10.0, 10.0)
            stuck = bool(rng.random() < 0.1)
            extra = rng.uniform(0.0, 1.5e-12)
            r = rng.random(3)
            p = p0.copy()
            _set(p, m, **{"fault.h": h, "fault.delta": d, "fault.extra_cli": extra, "fault.stuck": float(stuck)})
            _set(p, m, **{"rand.li": r[0], "rand.le1": r[1], "rand.le2": r[2]})
            if rng.random() < 0.3:  # inside the resistance window
                t0 = rng.uniform(
                    pv["limb.resistance_on_s"], max(pv["limb.resistance_off_s"], pv["limb.resistance_on_s"])
                )
            st = np.zeros(1, STATE_DTYPE)
            st[0]["y_m"], st[0]["v_m_s"], st[0]["p1_pa"], st[0]["p2_pa"], st[0]["valve"] = y, v, p1, p2, valve
            st[0]["reflex"] = reflex
            st[0]["chain"] = 1.0
            hit, n = _kernel_v1(
                st, t0, cfg.control_period_s, cfg.n_substeps, h * u + d, stuck, extra, b.plant[0:1], b.act[0:1],
                b.limb[0:1], b.sig[0:1], eng.cfg, r[0], r[1], r[2],
            )  # fmt: skip
            x = [y, v, p1, p2, valve, reflex]
            assert m.substeps(x, u, p) == n
            counts.add(n)
            xn, hs = m.period(n)(x, u, t0, p)
            xn = np.asarray(xn).ravel()
            ref = np.array([st[0][k] for k in ("y_m", "v_m_s", "p1_pa", "p2_pa", "valve", "reflex")])
            assert bool(hs) == hit
            floor = np.array([1e-3, 1e-3, 1e3, 1e3, 1e-3, 1e-3])
            worst = np.maximum(worst, np.abs(xn - ref) / np.maximum(np.abs(ref), floor))
            reflexes += pv["limb.reflex_gain_nm_s_per_rad"] > 0
            resist += pv["limb.resistance_torque_nm"] > 0
    print(scenario, "worst relative deviation per state", worst, "substep counts", sorted(counts))
    assert worst.max() <= 1e-13, worst
    assert len(counts) >= 2  # the orifice law's stiffness raised the count in some periods
    assert resist > 0
    if scenario == "harsh-v1":
        assert reflexes > 0


def test_v1_model_refuses_what_it_does_not_model() -> None:
    env = ExoKneeEHAEnv("realistic-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="v1=True"):
        SymbolicModel(env.config, chain=True).params_from_env(env)
    with pytest.raises(ValueError, match="chain=True"):
        SymbolicModel(env.config, v1=True)
    m = SymbolicModel(env.config, chain=True, v1=True)
    with pytest.raises(ValueError, match="second-order spool"):
        m.nominal_params(ActuationParams(valve_natural_frequency_rad_s=600.0, valve_damping_ratio=0.7))
    with pytest.raises(ValueError, match="n_substeps"):
        m.period(0)


@pytest.mark.parametrize("scenario", ["random", "harsh", "harsh-v2"])
def test_params_from_env_refreshes_only_the_period_entries(scenario: str) -> None:
    """The episode's vector read once, then per period only the draws and faults: equal to a full read every period."""
    env = ExoKneeEHAEnv(scenario)
    m = SymbolicModel(env.config, chain=scenario != "random", v1=scenario.endswith("-v2"))
    rng = np.random.default_rng(0)
    changed = 0
    for seed in (1000, 1006, 1044):
        env.reset(seed=seed)
        first = m.params_from_env(env)
        for _ in range(400):
            full = m.params_from_env(env)
            fast = m.params_from_env(env, episode=first)
            assert np.array_equal(fast, full)
            changed += not np.array_equal(full, first)
            _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, 1).astype(np.float32))
            if term or trunc:
                break
    assert changed > 0  # the leakage draws change every period
    with pytest.raises(ValueError, match="episode must be a parameter vector"):
        m.params_from_env(env, episode=first[:-1])
