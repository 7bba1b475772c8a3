"""Golden trajectories: the behaviour the refactors must keep, bit for bit.

Recorded once with the code as it stood before the engine refactor (commit db9af2b) and
checked by ``tests/exo_gym/test_golden.py``. Only public APIs are used (``gym.make``,
``gym.make_vec``, the SB3 VecEnvs, ``baselines.make_controller``), so the recorder runs
unchanged on any later version of the engine.

Each run is reduced to the SHA-256 digest of every recorded array (bit-identity) plus a
decimated copy of the float arrays (to say *where* a mismatch starts).

Re-record only when a change of behaviour is intended and explained in the commit:
``python tests/golden/record.py``.

Re-recorded twice since (``digests.json``, ``samples.npz``): the ideal integrator now
advances the load signals' sinusoids by rotation instead of calling ``sin`` at every RK4
stage time, and the reference's sinusoids are advanced from period to period the same way
(together 2-3x fewer ns per env-step), which changes results in the last bits. The first
version's record stays as ``digests_db9af2b.json`` and ``samples_db9af2b.npz``: the test
checks the default kernel against it within stated tolerances (|delta y| <= 1e-9 m over
the full runs; every termination, truncation and reset at the same step), and the kernel
with ``exact_sines=True`` against it bit for bit.

One intended change since db9af2b: in the residual SB3 VecEnv runs, the last entry of
``terminal_obs`` (the base action) is now the base action on the terminal observation,
as :class:`exo_gym.wrappers.ResidualAction` gives it, not the one of the tick before.
Only that entry changed (21 terminal rows per scenario, column 8; every other array of
every run compared equal in full); its two digests were updated alone, the rest is the
db9af2b record.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

HERE = Path(__file__).resolve().parent
ENV_ID = "exo_gym/ExoKneeEHA-v0"
SCENARIOS = ("paper", "random")
SEEDS = (0, 1, 2)
CONTROLLERS = ("blf-ftc-paper", "blf-ftc", "blf", "pid")
#: Info entries recorded (those of the first version; later versions may add keys).
INFO_KEYS = (
    "t",
    "y_p",
    "y_p_ref",
    "error",
    "theta",
    "theta_ref",
    "u_cmd",
    "u",
    "fault_h",
    "fault_delta",
    "constraint_violated",
    "y_p_ref_dot",
    "y_p_ref_ddot",
    "hit_stop",
)
SINGLE_STEPS = {"paper": 10_000, "random": 4_000}  # paper: through both fault windows
VECTOR_STEPS = 3_000
VECTOR_HORIZON = 1_200  # truncation inside the run, so autoreset is exercised
DECIMATE = 97
#: Extra keyword arguments of every env the runs make (the test sets ``exact_sines``).
ENV_KWARGS: dict = {}


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()).hexdigest()


class _Recorder:
    def __init__(self) -> None:
        self.rows: dict[str, list] = {}

    def add(self, **values) -> None:
        for k, v in values.items():
            self.rows.setdefault(k, []).append(np.array(v, copy=True))

    def add_info(self, info: dict, vector: bool) -> None:
        for k in INFO_KEYS:
            v = info[k]
            self.add(**{f"info.{k}": np.asarray(v, dtype=np.float64) if vector else float(v)})

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.rows.items()}


def _single_run(scenario: str, seed: int, controller: str | None) -> dict[str, np.ndarray]:
    from baselines import make_controller

    env = gym.make(ENV_ID, scenario=scenario, **ENV_KWARGS)
    rec = _Recorder()
    obs, info = env.reset(seed=seed)
    rec.add(obs=obs)
    rec.add_info(info, vector=False)
    ctrl = make_controller(controller, env) if controller else None
    rng = np.random.default_rng(seed)
    for _ in range(SINGLE_STEPS[scenario]):
        if ctrl is None:
            a = rng.uniform(-0.3, 0.3, 1).astype(np.float32)
        else:
            a, _ = ctrl.predict(obs)
        obs, r, te, tr, info = env.step(a)
        rec.add(obs=obs, action=np.asarray(a, np.float32), reward=float(r), terminated=bool(te), truncated=bool(tr))
        rec.add_info(info, vector=False)
        if te or tr:
            break
    # a second episode of the same env: seeding of later episodes
    obs, info = env.reset()
    rec.add(second_reset_obs=obs)
    return rec.arrays()


def _vector_run(scenario: str, controller: str | None) -> dict[str, np.ndarray]:
    from baselines import make_controller

    venv = gym.make_vec(
        ENV_ID,
        num_envs=len(SEEDS),
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        max_episode_steps=VECTOR_HORIZON,
        **ENV_KWARGS,
    )
    rec = _Recorder()
    obs, info = venv.reset(seed=list(SEEDS))
    rec.add(obs=obs)
    rec.add_info(info, vector=True)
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
        rec.add_info(info, vector=True)
    return rec.arrays()


def _sb3_run(scenario: str, residual: bool) -> dict[str, np.ndarray]:
    from baselines import make_controller
    from exo_gym.sb3 import ExoKneeResidualSB3VecEnv, ExoKneeSB3VecEnv

    n = len(SEEDS)
    if residual:
        venv = ExoKneeResidualSB3VecEnv(
            n,
            base_factory=lambda e: make_controller("blf-ftc", e),
            scale=0.1,
            decision_period=3,
            scenario=scenario,
            max_episode_steps=VECTOR_HORIZON // 3,
            **ENV_KWARGS,
        )
    else:
        venv = ExoKneeSB3VecEnv(n, scenario=scenario, max_episode_steps=VECTOR_HORIZON, **ENV_KWARGS)
    venv.seed(SEEDS[0])
    rec = _Recorder()
    obs = venv.reset()
    rec.add(obs=obs)
    rng = np.random.default_rng(11)
    steps = VECTOR_STEPS // 3 if residual else VECTOR_STEPS
    for _ in range(steps):
        a = rng.uniform(-1 if residual else -0.3, 1 if residual else 0.3, (n, 1)).astype(np.float32)
        obs, r, done, infos = venv.step(a)
        term = np.array([i.get("terminal_observation", np.zeros(obs.shape[1], np.float32)) for i in infos])
        trunc = np.array([i.get("TimeLimit.truncated", False) for i in infos])
        rec.add(obs=obs, action=a, reward=r, done=done, terminal_obs=term, time_limit=trunc)
    return rec.arrays()


def runs():
    """Yield ``(name, arrays)`` of every golden run."""
    for scenario in SCENARIOS:
        for seed in SEEDS:
            for controller in (None, *CONTROLLERS):
                yield (
                    f"single/{scenario}/seed{seed}/{controller or 'random-actions'}",
                    _single_run(scenario, seed, controller),
                )
        for controller in (None, *CONTROLLERS):
            yield f"vector/{scenario}/seeds0-2/{controller or 'random-actions'}", _vector_run(scenario, controller)
        yield f"sb3/{scenario}/seed0/random-actions", _sb3_run(scenario, residual=False)
        yield f"sb3-residual/{scenario}/seed0/blf-ftc+random-residual", _sb3_run(scenario, residual=True)


def summarise(arrays: dict[str, np.ndarray]) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """(digests, decimated float copies) of one run."""
    digests = {k: _digest(v) for k, v in sorted(arrays.items())}
    samples = {k: v[::DECIMATE].astype(np.float64) for k, v in arrays.items() if v.dtype.kind == "f"}
    return digests, samples


def main() -> None:
    import exo_gym  # noqa: F401  (registers the env)

    digests: dict[str, dict[str, str]] = {}
    samples: dict[str, np.ndarray] = {}
    for name, arrays in runs():
        d, s = summarise(arrays)
        digests[name] = d
        for k, v in s.items():
            samples[f"{name}|{k}"] = v
        print(name, {k: v.shape for k, v in arrays.items() if k in ("obs", "reward")}, file=sys.stderr)
    (HERE / "digests.json").write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
    np.savez_compressed(HERE / "samples.npz", **samples)


if __name__ == "__main__":
    main()
