"""The MPC baselines (baselines.mpc): the estimator follows a fault, the controller tracks, the oracle is labelled."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi", reason="baselines.mpc needs casadi (pip install 'exo-gym[mpc]')")
pytest.importorskip("daqp", reason="baselines.mpc needs daqp (pip install 'exo-gym[mpc]')")

from policy_helpers import EveryRow  # noqa: E402

from baselines import mpc  # noqa: E402
from baselines.mpc import MPCController, OracleMPC, nominal_design  # noqa: E402
from baselines.policies import PRIVILEGED, make_policy  # noqa: E402
from exo_gym.env import ExoKneeEHAEnv  # noqa: E402


def test_estimator_follows_the_effectiveness_fault_onset() -> None:
    """Paper scenario: h = 0.4 from t = 2 s; the EKF's h is near 1 before and near 0.4 within 0.1 s after."""
    env = ExoKneeEHAEnv("paper")
    c = MPCController(env)
    obs, info = env.reset(seed=0)
    c.reset(1)
    h_hat, h_true, err = [], [], []
    for _ in range(int(2.3 / env.dt)):
        a, _ = c.predict(obs)
        obs, _, term, _, info = env.step(a)
        assert not term
        h_hat.append(c.estimates(0)["h"])
        h_true.append(info["fault_h"])
        err.append(info["error"])
    h_hat, h_true = np.array(h_hat), np.array(h_true)
    onset = int(np.argmax(h_true < 1.0))
    assert 0 < onset and h_true[onset] == pytest.approx(0.4)
    before = h_hat[onset - 400 : onset]
    after = h_hat[onset + 200 : onset + 600]  # 0.1-0.3 s after the onset
    assert np.all(np.abs(before - 1.0) < 0.2)
    assert np.all(np.abs(after - 0.4) < 0.15)
    assert np.max(np.abs(err)) < 5 * env.k_c  # no termination; the onset itself costs about 1.9 mm (measured)


def test_mpc_knows_only_the_datasheet(tmp_path, monkeypatch) -> None:
    """The MPC's model is the same for every episode of a tier: it never reads the draw.

    Building it (CasADi's JIT through the system compiler) leaves no file in the working directory.
    """
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(mpc, "_CACHE", {})  # compile here, whatever an earlier test built
    env = ExoKneeEHAEnv("realistic")
    c = MPCController(env)
    assert list(tmp_path.iterdir()) == []
    p0 = c._p_nom.copy()
    env.reset(seed=1)
    c.predict(env.reset(seed=2)[0])
    assert np.array_equal(p0, c._p_nom)
    act, limb = nominal_design(env.config)
    assert act.input_delay_steps == env.config.tier_config.input_delay_steps[1]
    assert 0.6e-3 < act.valve_tau_s < 2.5e-3 and limb.inertia_kg_m2 > 0
    assert not c.privileged


def test_a_diverged_estimate_restarts_the_filter_and_the_action_stays_finite(monkeypatch) -> None:
    """A non-finite EKF state (seen on harsh-v1, where the nominal model is far from the plant) is reset, counted."""
    env = ExoKneeEHAEnv("realistic")
    c = MPCController(env)
    obs, _ = env.reset(seed=1000)
    c.reset(1)
    for _ in range(5):
        obs = env.step(c.predict(obs)[0])[0]
    ekf = c._ekf

    def diverging(r, si):
        ekf(r, si)
        r["z"][1] = np.nan

    monkeypatch.setattr(c, "_ekf", diverging)
    for k in range(3):
        a, _ = c.predict(obs)
        assert np.all(np.isfinite(a)) and c.estimator_resets == k + 1
        assert np.all(np.isfinite(c._rows_state[0]["z"]))
        obs = env.step(a)[0]


def test_oracle_is_labelled_privileged_and_tracks() -> None:
    env = ExoKneeEHAEnv("realistic")
    pol, name = make_policy("oracle", env)
    assert isinstance(pol, OracleMPC) and pol.privileged and name in PRIVILEGED
    obs, _ = env.reset(seed=1000)
    pol.reset(1)
    worst = 0.0
    for _ in range(400):
        a, _ = pol.predict(obs)
        obs, _, term, _, info = env.step(a)
        assert not term
        worst = max(worst, abs(info["error"]))
    assert worst < 0.2 * env.k_c


def test_the_oracle_reads_each_new_episodes_draw_without_episode_start() -> None:
    """The oracle keeps an episode's draw; a new episode (another seed, or the same seed again) is read anew."""
    env = ExoKneeEHAEnv("realistic")
    pol, _ = make_policy("oracle", env)
    for seed in (1000, 1001, 1001):
        obs, _ = env.reset(seed=seed)
        fresh = pol._fn.model.params_from_env(env)
        for _ in range(30):
            obs = env.step(pol.predict(obs)[0])[0]  # no episode_start: the oracle tells by the env's records
        r = pol._rows_state[0]
        assert np.array_equal(r["p_episode"], fresh), seed


def test_the_compiled_rollout_is_the_reference_graph() -> None:
    """The rollout compiled to C (over the plant states only) gives the MX graph's numbers on CasADi's VM."""
    env = ExoKneeEHAEnv("realistic-v1")
    c = MPCController(env)
    obs, _ = env.reset(seed=1000)
    c.reset(1)
    fn = c._fn
    roll = fn.rollout(c.horizon, c.u_max)
    ref = fn.rollout_graph(c.horizon, c.u_max, reference=True)
    for _ in range(3):
        for _ in range(40):
            obs = env.step(c.predict(obs)[0])[0]
        r = c._rows_state[0]
        a_bar = np.r_[r["a"][1:], r["a"][-1]]
        got = [np.array(x, copy=True) for x in roll(r["z"], a_bar, 0.0, c._p_nom)]
        want = [np.array(x).reshape(g.shape) for x, g in zip(ref(r["z"], a_bar, 0.0, c._p_nom), got, strict=True)]
        for g, w in zip(got, want, strict=True):
            assert np.all(np.isfinite(g)) and np.any(g != 0.0)
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * np.max(np.abs(w)))


def _numpy_ekf(c: MPCController, r: dict, si: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The EKF period written in numpy (the formulation the compiled one follows); returns (z, P, gated)."""
    fn = c._fn
    zn, A, _ = fn.step(r["z"], c.u_max * r["u_last"], 0.0, c._p_nom)
    z, gated = zn.copy(), r["gated"].copy()
    P = A @ r["P"] @ A.T + c._Q
    innov = np.array([si[0], si[2], si[3]]) / fn.sz[[0, 2, 3]] - z[[0, 2, 3]]
    use = np.ones(3, dtype=bool)
    for j in range(3):
        s = P[(0, 2, 3)[j], (0, 2, 3)[j]] + c._R[j, j]
        if innov[j] ** 2 > c.options["gate_sigma"] ** 2 * s and gated[j] < c.gate_reset_steps:
            use[j] = False
            gated[j] += 1
        else:
            gated[j] = 0
    if use.any():
        H = c._Hm[use]
        S = H @ P @ H.T + c._R[np.ix_(use, use)]
        K = np.linalg.solve(S, H @ P).T
        z = z + K @ innov[use]
        IKH = np.eye(fn.nz) - K @ H
        P = IKH @ P @ IKH.T + K @ c._R[np.ix_(use, use)] @ K.T
    z[fn.nx + 1] = min(max(z[fn.nx + 1], 0.2), 1.0)
    return z, P, gated


@pytest.mark.parametrize("gate_channel", [None, 0, 2])
def test_the_compiled_ekf_is_the_numpy_formulation(gate_channel) -> None:
    """The compiled EKF period (prediction, 6-sigma gate, Joseph update) agrees with numpy's to 1e-10."""
    env = ExoKneeEHAEnv("realistic-v1")
    c = MPCController(env)
    obs, _ = env.reset(seed=1000)
    c.reset(1)
    for _ in range(60):
        obs = env.step(c.predict(obs)[0])[0]
    r = c._rows_state[0]
    si = obs.astype(np.float64) * c._scale + c._shift
    if gate_channel is not None:  # a sensor jump far beyond the gate on one channel
        si[(0, 2, 3)[gate_channel]] += (
            1e3 * np.sqrt(c._R[gate_channel, gate_channel]) * c._fn.sz[(0, 2, 3)[gate_channel]]
        )
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
    z, P, gated = _numpy_ekf(c, before, si)
    c._ekf(r, si)
    assert np.array_equal(r["gated"], gated)
    if gate_channel is not None:
        assert gated[gate_channel] == before["gated"][gate_channel] + 1
    np.testing.assert_allclose(r["z"], z, rtol=1e-10, atol=1e-10 * np.max(np.abs(z)))
    np.testing.assert_allclose(r["P"], P, rtol=1e-8, atol=1e-10 * np.max(np.abs(P)))


@pytest.mark.slow  # 52 s; test_shield's skipping test checks the same set_active path through the filter
def test_finished_episodes_cost_nothing_and_change_nothing() -> None:
    """The batched loop asks mpc only for the envs still running; every episode's result is the same bit for bit.

    harsh-v1 seeds 1044 and 1000 terminate at periods 214 and 1007 (their full episodes, as in
    docs/figures/mpc), seed 1033 runs to the 1100-period cut.
    """
    import json
    from pathlib import Path

    from baselines.evaluation import evaluate
    from exo_gym.vector import ExoKneeEHAVectorEnv

    venv = ExoKneeEHAVectorEnv(num_envs=1, scenario="harsh-v1")
    seeds = [1044, 1000, 1033]
    skip, every = MPCController(venv), MPCController(venv)
    venv.close()
    a = evaluate(skip, "harsh-v1", seeds, max_steps=1100, reference=None)
    b = evaluate(EveryRow(every), "harsh-v1", seeds, max_steps=1100, reference=None)
    assert [p["n_steps"] for p in a["per_seed"]] == [214, 1007, 1100]
    assert a["per_seed"] == b["per_seed"]
    assert len(skip.step_times_s) == 214 + 1007 + 1100  # one controller step per env and recorded period
    assert len(every.step_times_s) == 3 * 1100
    assert skip._active is None  # the loop leaves the controller computing every env again
    stored = Path(__file__).resolve().parents[2] / "docs" / "figures" / "mpc" / "harsh-v1-1000-1049.json"
    if stored.is_file():  # the full episodes of the shipped 100-episode run
        ref = {p["seed"]: p for p in json.loads(stored.read_text())["per_seed"]}
        for p in a["per_seed"][:2]:
            assert p == ref[p["seed"]]
