"""The predictive safety filter (baselines.shield): it saves a reckless policy, passes a certified one, refuses misuse."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi", reason="baselines.shield needs casadi (pip install 'exo-gym[mpc]')")
pytest.importorskip("daqp", reason="baselines.shield needs daqp (pip install 'exo-gym[mpc]')")

from policy_helpers import EveryRow  # noqa: E402

from baselines.controllers import make_controller  # noqa: E402
from baselines.evaluation import evaluate  # noqa: E402
from baselines.shield import SafetyFilter, make_shield  # noqa: E402
from exo_gym.env import ExoKneeEHAEnv  # noqa: E402


class _Open:
    """Opens the valve fully, always: the rod runs into the bound within a few ms."""

    name = "open"

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        obs = np.asarray(obs)
        return np.ones(obs.shape[:-1] + (1,), dtype=np.float32), state


class _Recorder:
    """Records what the wrapped controller proposed."""

    def __init__(self, inner) -> None:  # noqa: ANN001
        self.inner, self.name, self.proposed = inner, inner.name, []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        a, s = self.inner.predict(obs, episode_start=episode_start)
        self.proposed.append(np.array(a, dtype=np.float64).ravel())
        return a, s


def _run(env: ExoKneeEHAEnv, policy, steps: int) -> tuple[list[float], list[float], bool]:  # noqa: ANN001
    obs, _ = env.reset(seed=1000)
    errors, actions = [], []
    for _ in range(steps):
        a, _ = policy.predict(obs)
        obs, _, term, _, info = env.step(a)
        errors.append(info["error"])
        actions.append(float(np.ravel(a)[0]))
        if term:
            return errors, actions, True
    return errors, actions, False


def test_the_filter_keeps_a_reckless_policy_inside_the_bound() -> None:
    """realistic-v1: a fully open valve terminates within 0.02 s; filtered, it is held near the bound for 0.25 s."""
    env = ExoKneeEHAEnv("realistic-v1")
    _, _, terminated = _run(env, _Open(), 500)
    assert terminated
    shield = SafetyFilter(env, _Open())
    errors, _, terminated = _run(env, shield, 500)
    assert not terminated
    assert np.max(np.abs(errors)) < 3.0 * env.k_c  # held near the bound (measured: 1.4 mm = 2.8 k_c at most)
    assert shield.intervention_rate > 0.9


def test_a_certified_action_passes_unchanged() -> None:
    """blf-chain on realistic-v1 holds the bound: the filter passes its action bit for bit in most periods."""
    env = ExoKneeEHAEnv("realistic-v1")
    rec = _Recorder(make_controller("blf-chain", env))
    shield = SafetyFilter(env, rec)
    _, actions, terminated = _run(env, shield, 400)
    assert not terminated
    proposed = np.concatenate(rec.proposed).astype(np.float32)
    same = np.asarray(actions, dtype=np.float32) == proposed
    assert same.mean() >= 1.0 - shield.intervention_rate - 1e-9
    assert same.mean() > 0.8
    assert shield.periods == 400


def test_the_filter_refuses_misuse() -> None:
    env = ExoKneeEHAEnv("realistic-v1")
    pid = make_controller("pid", env)
    with pytest.raises(ValueError, match="margin"):
        SafetyFilter(env, pid, margin=1.5)
    with pytest.raises(ValueError, match="margin"):
        SafetyFilter(env, pid, margin=0.0)
    with pytest.raises(TypeError, match="predict"):
        SafetyFilter(env, object())
    with pytest.raises(ValueError, match="unknown shield"):
        make_shield("cbf", pid, env)
    with pytest.raises(ValueError, match="unknown shield"):
        evaluate("pid", "realistic-v1", [1000], max_steps=5, shield="nosuch", reference=None)
    with pytest.raises(ValueError, match="privileged"):
        evaluate("oracle", "realistic-v1", [1000], max_steps=5, shield="mpc", reference=None)


def test_evaluate_reports_the_intervention_rate() -> None:
    res = evaluate("pid", "realistic-v1", [1000], max_steps=200, shield="mpc", reference=None)
    assert res["policy"] == "pid+shield" and res["shield"] == "mpc"
    assert 0.0 <= res["shield_intervention_rate"] <= 1.0


def test_benchmark_adds_the_shielded_methods(tmp_path) -> None:  # noqa: ANN001
    """run_benchmark(shield=...) evaluates each method that is not privileged once more, inside the filter."""
    from baselines.benchmark import run_benchmark

    with pytest.raises(ValueError, match="unknown shield"):
        run_benchmark(["pid"], tmp_path, tier="realistic-v1", seeds=[1000], max_steps=5, shield="cbf", progress=False)
    res = run_benchmark(
        ["pid", "oracle"], tmp_path, tier="realistic-v1", seeds=[1000], max_steps=40, shield="mpc", progress=False
    )
    assert list(res["summary"]) == ["pid", "pid+shield", "oracle"]  # the bound is not shielded, and listed last
    shielded = res["summary"]["pid+shield"]
    assert shielded["policy"] == "pid+shield" and 0.0 <= shielded["shield_intervention_rate"] <= 1.0
    assert shielded["budget"].startswith("scripted + shield (")
    assert "| pid+shield | scripted + shield (" in res["table"]


def test_the_filter_skips_finished_episodes_bit_for_bit() -> None:
    """pid+shield on harsh-v1: episodes end at different periods; the loop filters only the running ones.

    The result equals that of a loop that filters every env at every period, and the intervention
    rate counts the recorded periods only.
    """
    from exo_gym.vector import ExoKneeEHAVectorEnv

    venv = ExoKneeEHAVectorEnv(num_envs=1, scenario="harsh-v1")
    skip = SafetyFilter(venv, make_controller("pid", venv))
    every = SafetyFilter(venv, make_controller("pid", venv))
    venv.close()
    seeds = [1000, 1001, 1002]
    a = evaluate(skip, "harsh-v1", seeds, max_steps=600, reference=None)
    b = evaluate(EveryRow(every), "harsh-v1", seeds, max_steps=600, reference=None)
    assert a["per_seed"] == b["per_seed"]
    n = [p["n_steps"] for p in a["per_seed"]]
    assert len(set(n)) > 1, n  # the episodes end at different periods (else the test shows nothing)
    assert skip.periods == sum(n) and every.periods == 3 * 600


def test_evaluate_counts_the_filtered_periods() -> None:
    res = evaluate("pid", "realistic-v1", [1000, 1001], max_steps=100, shield="mpc", reference=None)
    assert res["shield_periods"] == sum(p["n_steps"] for p in res["per_seed"])
    assert res["shield_intervention_rate"] == res["shield_interventions"] / res["shield_periods"]


@pytest.mark.slow
def test_the_filter_in_worker_processes_counts_every_process() -> None:
    seeds = [1000, 1001, 1002]
    one = evaluate("pid", "realistic-v1", seeds, max_steps=100, shield="mpc", reference=None)
    two = evaluate("pid", "realistic-v1", seeds, max_steps=100, shield="mpc", reference=None, workers=2)
    assert two["per_seed"] == one["per_seed"]
    for key in ("shield_interventions", "shield_periods", "shield_intervention_rate"):
        assert two[key] == one[key], key
    assert two["controller_timing"]["n_controller_steps"] == one["controller_timing"]["n_controller_steps"] == 300
    assert two["controller_timing"]["n_solves"] == one["controller_timing"]["n_solves"]
