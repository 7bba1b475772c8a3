"""Batched evaluation through the native vector env equals the serial runner."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import exo_gym
from baselines import CONTROLLERS, make_controller
from baselines.agents import load_agent, pretrained_names
from baselines.evaluation import evaluate, run_batch
from baselines.metrics import episode_metrics
from baselines.protocol import PROTOCOL_ENV_KWARGS
from baselines.runner import run_episode

SEEDS = [1000, 1001, 1002]


def _serial(make, seeds, max_steps):
    # the protocol's env arguments (exact_sines), as evaluate's vector envs get them
    env = gym.make(exo_gym.ENV_ID, scenario="random", max_episode_steps=max_steps, **PROTOCOL_ENV_KWARGS)
    out = [{"seed": s, **episode_metrics(run_episode(make(env), env, seed=s))} for s in seeds]
    env.close()
    return out


@pytest.mark.parametrize("name", CONTROLLERS)
def test_batched_equals_serial_for_every_controller(name):
    res = evaluate(name, "random", SEEDS, max_steps=3000, reference=None)
    assert res["per_seed"] == _serial(lambda env: make_controller(name, env), SEEDS, 3000)


def test_batched_equals_serial_at_the_protocol_length_with_chunks():
    seeds = [1000, 1003, 1004]
    res = evaluate("pid", "random", seeds, batch_size=2, reference=None)
    assert not res["protocol"] and res["max_steps"] == 20000  # three of the benchmark seeds: not the protocol
    assert all(p["n_steps"] == 20000 for p in res["per_seed"])
    assert res["per_seed"] == _serial(lambda env: make_controller("pid", env), seeds, 20000)


def test_records_stop_at_the_end_of_the_first_episode():
    recs = run_batch(make_controller("blf-ftc-paper", gym.make(exo_gym.ENV_ID)), [1000, 1001], max_steps=3000)
    for r in recs:
        assert r["terminated"] and r["n_steps"] < 3000
        assert r["t"].shape == (r["n_steps"] + 1,)
        assert r["t"][-1] == pytest.approx(r["n_steps"] * 5e-4)
        assert abs(r["error"][-1]) > 10 * r["k_c"]  # the terminating step, not an autoreset one


@pytest.mark.skipif("residual-sac-ftc" not in pretrained_names(), reason="pretrained agent not shipped")
def test_residual_agent_batched_equals_serial():
    name = "residual-sac-ftc"
    serial = _serial(lambda env: load_agent(name, env), SEEDS[:2], 2000)
    # one env per batch: the same torch shapes as the serial run, so bit for bit
    assert evaluate(name, "random", SEEDS[:2], max_steps=2000, batch_size=1, reference=None)["per_seed"] == serial
    # stacked observations: torch may round differently in a batch
    batched = evaluate(name, "random", SEEDS[:2], max_steps=2000, reference=None)["per_seed"]
    for b, s in zip(batched, serial, strict=True):
        assert b["n_steps"] == s["n_steps"] and b["terminated"] == s["terminated"]
        for key in ("rmse_m", "max_abs_error_m", "u_rms"):
            assert b[key] == pytest.approx(s[key], rel=1e-4), key


class _Counter:
    def __init__(self):
        self.n = 0

    def update(self, k):
        self.n += k


class _Zero:
    """Any object with predict(obs) (no episode_start, no reset) is a policy."""

    def predict(self, obs):
        return np.zeros((len(obs), 1), dtype=np.float32), None


def test_any_predict_object_and_progress_counts_env_steps():
    bar = _Counter()
    recs = run_batch(_Zero(), [1000, 1001, 1002], max_steps=400, progress=bar)
    assert bar.n == sum(r["n_steps"] for r in recs) > 0
    res = evaluate(_Zero(), "paper", [0, 1], max_steps=400, name="zero")
    assert res["policy"] == "zero" and res["reference"] == "blf-ftc"
    assert 0 < res["score"] < 1, "doing nothing is worse than blf-ftc"


def test_evaluate_defaults_to_the_tier_benchmark_seeds_and_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown controller"):
        evaluate("lqr", "random", [0], max_steps=10)
    with pytest.raises(ValueError, match="max_steps"):
        evaluate("pid", "random", [0], max_steps=0)
    with pytest.raises(ValueError, match="unknown tier"):
        evaluate("pid", "moon", [0], max_steps=10)
    res = evaluate("blf-ftc-paper", "random", max_steps=50, reference=None)
    assert res["seeds"] == list(range(1000, 1100)) and res["n_episodes"] == 100


@pytest.mark.parametrize("seeds", ["12", [1.9], [True], 7, [-1], []])
def test_evaluate_refuses_seeds_that_are_not_a_list_of_integers(seeds):
    with pytest.raises(ValueError, match="seeds"):
        evaluate("pid", "random", seeds, max_steps=10)


class _MustNotRun:
    def predict(self, obs):
        raise AssertionError("the run started")


def test_a_mistyped_reference_fails_before_the_run():
    with pytest.raises(ValueError, match="unknown reference 'blf_ftc'"):
        evaluate(_MustNotRun(), "random", [0], max_steps=10, reference="blf_ftc")


def test_the_reference_is_chosen_by_the_policy_not_by_its_label():
    res = evaluate("pid", "paper", [0], max_steps=400, name="blf-ftc", reference="blf-ftc")
    ref = evaluate("blf-ftc", "paper", [0], max_steps=400, reference=None)
    assert res["score"] != 1.0 and res["per_seed"][0]["rmse_m"] > ref["per_seed"][0]["rmse_m"]


def test_a_policy_object_run_residually_refuses_scale_zero_and_period_zero():
    with pytest.raises(ValueError, match="scale"):
        evaluate(_Zero(), "random", [0], max_steps=10, residual_base="pid", scale=0.0, reference=None)
    with pytest.raises(ValueError, match="decision_period"):
        evaluate(_Zero(), "random", [0], max_steps=10, residual_base="pid", decision_period=0, reference=None)


class _Const:
    """A policy that answers every batch with ``make(n)``."""

    name = "const-policy"

    def __init__(self, make):
        self.make = make

    def predict(self, obs, deterministic=True):
        return self.make(len(obs)), None


@pytest.mark.parametrize(
    ("make", "what"),
    [
        (lambda n: np.full((n, 1), "0.5"), "real numeric"),
        (lambda n: np.full((n, 1), True), "real numeric"),
        (lambda n: np.full((n, 1), 0.5 + 0j), "real numeric"),
        (lambda n: None, "real numeric"),
        (lambda n: 0.5, "shape"),
        (lambda n: np.zeros((n + 1, 1)), "shape"),
        (lambda n: np.zeros((n, 2)), "shape"),
        (lambda n: np.full((n, 1), np.nan), "finite"),
    ],
)
def test_evaluate_holds_a_policy_to_the_env_step_action_contract(make, what):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning either: an error
        with pytest.raises(ValueError, match=f"policy 'const-policy' returned an invalid action.*{what}"):
            evaluate(_Const(make), "random", [0, 1], max_steps=5, reference=None)


def test_a_finite_action_beyond_float32_is_clipped_like_env_step():
    big = evaluate(_Const(lambda n: np.full((n, 1), 1e39)), "random", [0, 1], max_steps=50, reference=None)
    one = evaluate(_Const(lambda n: np.ones((n, 1))), "random", [0, 1], max_steps=50, reference=None)
    assert [p["rmse_m"] for p in big["per_seed"]] == [p["rmse_m"] for p in one["per_seed"]]


def test_repeated_seeds_warn_that_they_count_again():
    with pytest.warns(UserWarning, match=r"seeds repeat \[3\].*3 episodes, 2 distinct"):
        res = evaluate("pid", "random", [3, 4, 3], max_steps=5, reference=None)
    assert len(res["per_seed"]) == 3


def test_the_protocol_steps_with_the_published_arithmetic_and_reproduces_a_published_episode():
    """evaluate() pins exact_sines=True: blf-chain's realistic-v1 episode of seed 1095 as published, bit for bit.

    The default kernel (sinusoids by rotation) differs by rounding, which this high-gain
    controller amplifies to a 5.6 % different RMS error over that episode: the check can fail.
    """
    import json
    from pathlib import Path

    from baselines.evaluation import _make_vec

    venv = _make_vec("realistic-v1", 1, 10, None)
    assert venv.config.exact_sines is True
    venv.close()
    published = json.loads(
        (Path(__file__).resolve().parents[2] / "docs/figures/benchmark/realistic-v1/benchmark.json").read_text()
    )
    want = next(r for r in published["per_seed"]["blf-chain"] if r["seed"] == 1095)
    got = evaluate("blf-chain", "realistic-v1", [1095], reference=None)["per_seed"][0]
    assert got["rmse_m"] == want["rmse_m"] and got["u_cmd_tv"] == want["u_cmd_tv"]
    fast = evaluate("blf-chain", "realistic-v1", [1095], reference=None, env_kwargs={"exact_sines": False})
    assert fast["per_seed"][0]["rmse_m"] != want["rmse_m"]


def test_worker_processes_give_the_same_results_in_seed_order():
    seeds = [1003, 1000, 1004, 1001, 1002]  # shares of one seed for two processes; results in this order
    one = evaluate("blf-ftc", "random", seeds, max_steps=400, reference=None, keep_records=[1004])
    two = evaluate("blf-ftc", "random", seeds, max_steps=400, reference=None, keep_records=[1004], workers=2)
    assert two["workers"] == 2 and "workers" not in one
    assert [p["seed"] for p in two["per_seed"]] == seeds
    assert two["per_seed"] == one["per_seed"]
    assert two["rmse_m"] == one["rmse_m"]
    (a,), (b,) = one["records"], two["records"]
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def test_workers_are_checked():
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="workers must be a positive integer"):
            evaluate("pid", "random", [1000], max_steps=5, reference=None, workers=bad)

    class Local:  # a class defined in a function does not pickle
        def predict(self, obs, **_):
            return np.zeros((obs.shape[0], 1)), None

    with pytest.raises(ValueError, match="cannot be pickled"):
        evaluate(Local(), "random", [1000, 1001], max_steps=5, reference=None, workers=2)
    # one seed: one process, whatever the policy
    assert "workers" not in evaluate(Local(), "random", [1000], max_steps=5, reference=None, workers=2)
