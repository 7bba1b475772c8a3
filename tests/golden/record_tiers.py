"""Golden trajectories of the tiers, checked by ``tests/exo_gym/test_golden.py``.

Two records, each to stay bit for bit:

* the v0 tiers (``realistic``, ``harsh``, ``paper-realistic``, ``paper-harsh``:
  ``tier_digests.json``, ``tier_samples.npz``);
* the v1 tiers (``realistic-v1``, ``harsh-v1``, ``harsh-v2``: ``v1_tier_digests.json``,
  ``v1_tier_samples.npz``).

Recorded again when the reference's sinusoids came to be advanced by rotation (which
changes results in the last bits). The records of the kernel before (commit 675dcc6,
every reference value by ``sin``; ``*_675dcc6``) are the published behaviour: the test
checks the default kernel against them within stated tolerances and the kernel with
``exact_sines=True`` against them bit for bit. The v0 tiers' record was made before the
v1 effects were added to the kernel, the v1 tiers' before the kernel's compile-time
restructuring; both kept every bit through those changes.

Public APIs only (``gym.make``, ``gym.make_vec``, ``baselines.make_controller``), every
info entry of the v0 tiers, with autoresets in the vector runs.

Re-record only for an intended, explained change: ``python tests/golden/record_tiers.py [v0|v1]``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

HERE = Path(__file__).resolve().parent
SCENARIOS = ("realistic", "harsh", "paper-realistic", "paper-harsh")
V1_SCENARIOS = ("realistic-v1", "harsh-v1", "harsh-v2")
#: (scenarios, digests file, samples file) of each record
RECORDS = {
    "v0": (SCENARIOS, "tier_digests.json", "tier_samples.npz"),
    "v1": (V1_SCENARIOS, "v1_tier_digests.json", "v1_tier_samples.npz"),
}
#: The records of the kernel that computed every sinusoid with ``sin`` (the published behaviour)
EXACT_RECORDS = {
    "v0": ("tier_digests_675dcc6.json", "tier_samples_675dcc6.npz"),
    "v1": ("v1_tier_digests_675dcc6.json", "v1_tier_samples_675dcc6.npz"),
}
SEEDS = (0, 1, 2)
#: Every info key of the v0 tiers (later versions may add keys; these are compared).
INFO_KEYS = (
    "t", "y_p", "y_p_ref", "error", "theta", "theta_ref", "u_cmd", "u", "fault_h", "fault_delta",
    "constraint_violated", "y_p_ref_dot", "y_p_ref_ddot", "hit_stop", "cost", "valve_opening", "y_p_measured",
    "fault_valve_stuck", "fault_leak_growth", "sensor_fault_position", "sensor_fault_pressure_bore",
    "sensor_fault_pressure_rod",
)  # fmt: skip
SINGLE_STEPS = 3_000
VECTOR_STEPS = 2_000
VECTOR_HORIZON = 700
DECIMATE = 97
#: Extra keyword arguments of every env the runs make (the test sets ``exact_sines``).
ENV_KWARGS: dict = {}


def _load_base():
    import importlib.util

    spec = importlib.util.spec_from_file_location("golden_record", HERE / "record.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _single_run(scenario: str, seed: int, controller: str | None) -> dict[str, np.ndarray]:
    from baselines import make_controller

    base = _load_base()
    env = gym.make("exo_gym/ExoKneeEHA-v0", scenario=scenario, **ENV_KWARGS)
    rec = base._Recorder()
    obs, info = env.reset(seed=seed)
    rec.add(obs=obs, **{f"info.{k}": float(info[k]) for k in INFO_KEYS})
    ctrl = make_controller(controller, env) if controller else None
    rng = np.random.default_rng(seed)
    for _ in range(SINGLE_STEPS):
        a = rng.uniform(-0.3, 0.3, 1).astype(np.float32) if ctrl is None else ctrl.predict(obs)[0]
        obs, r, te, tr, info = env.step(a)
        rec.add(obs=obs, action=np.asarray(a, np.float32), reward=float(r), terminated=bool(te), truncated=bool(tr))
        rec.add(**{f"info.{k}": float(info[k]) for k in INFO_KEYS})
        if te or tr:
            break
    obs, info = env.reset()
    rec.add(second_reset_obs=obs)
    return rec.arrays()


def _vector_run(scenario: str, controller: str | None) -> dict[str, np.ndarray]:
    from baselines import make_controller

    base = _load_base()
    venv = gym.make_vec(
        "exo_gym/ExoKneeEHA-v0", num_envs=len(SEEDS), vectorization_mode="vector_entry_point",
        scenario=scenario, max_episode_steps=VECTOR_HORIZON, **ENV_KWARGS,
    )  # fmt: skip
    rec = base._Recorder()
    obs, info = venv.reset(seed=list(SEEDS))
    rec.add(obs=obs)
    ctrl = make_controller(controller, venv) if controller else None
    rng = np.random.default_rng(7)
    start = np.ones(len(SEEDS), dtype=bool)
    for _ in range(VECTOR_STEPS):
        if ctrl is None:
            a = rng.uniform(-0.3, 0.3, (len(SEEDS), 1)).astype(np.float32)
        else:
            a, _ = ctrl.predict(obs, episode_start=start)
        obs, r, te, tr, info = venv.step(a)
        start = te | tr
        rec.add(obs=obs, action=np.asarray(a, np.float32), reward=r, terminated=te, truncated=tr)
        rec.add(**{f"info.{k}": np.asarray(info[k], dtype=np.float64) for k in INFO_KEYS})
    return rec.arrays()


def runs(scenarios: tuple[str, ...] = SCENARIOS):
    """Yield ``(name, arrays)`` of every tier golden run of ``scenarios``."""
    for scenario in scenarios:
        for seed in SEEDS:
            for controller in (None, "blf-chain"):
                yield (
                    f"single/{scenario}/seed{seed}/{controller or 'random-actions'}",
                    _single_run(scenario, seed, controller),
                )
        for controller in (None, "blf-chain"):
            yield f"vector/{scenario}/seeds0-2/{controller or 'random-actions'}", _vector_run(scenario, controller)


def main(which: str = "v0") -> None:
    import exo_gym  # noqa: F401

    base = _load_base()
    scenarios, digests_file, samples_file = RECORDS[which]
    digests: dict[str, dict[str, str]] = {}
    samples: dict[str, np.ndarray] = {}
    for name, arrays in runs(scenarios):
        d, s = base.summarise(arrays)
        digests[name] = d
        for k, v in s.items():
            samples[f"{name}|{k}"] = v
        print(name, {k: v.shape for k, v in arrays.items() if k in ("obs", "reward")}, file=sys.stderr)
    (HERE / digests_file).write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
    np.savez_compressed(HERE / samples_file, **samples)


if __name__ == "__main__":
    main(*sys.argv[1:])
