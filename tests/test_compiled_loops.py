"""The compiled batch loops keep no reference count per env.

numba keeps an atomic reference-count pair on an array for each view of it, or each array
passed to an inlined helper, that it cannot prove short-lived (one that lives across a
called function or a loop of the helper). In a batch loop that pair runs once per env, and
the two threads of a threaded loop contend for the same count: the BLF loop with three such
arrays ran at 68 ns an env against 47 without. Here each loop's own machine function is read
(its LLVM IR, compiled afresh in a child process with the cache off) and every array may be
counted at most once: on entry, for the loop's own arguments.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_CHILD = r"""
import collections, re
import gymnasium as gym, numpy as np, exo_gym
from exo_gym import kernels as k
from exo_gym.params import SensingParams
from baselines import make_controller
from baselines import _blf_kernels as blf
from baselines import pid

for env_id in (exo_gym.ENV_ID, "exo_gym/ExoKneeEHA-Realistic-v1"):
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    ctrl, other = make_controller("blf-ftc", venv), make_controller("pid", venv)
    for _ in range(2):
        a, _ = ctrl.predict(obs)
        other.predict(obs)
        obs = venv.step(a)[0]
venv = gym.make_vec(exo_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
venv.reset(seed=0, options={"sensing": SensingParams(position_noise_m=5e-6)})
venv.step(np.zeros((2, 1), np.float32))  # the full loop: an env on the chain in an ideal configuration
loops = (k._reset_rows, k._ideal_reset_rows, k._step_rows, k._ideal_step_rows, k._chain_step_rows, blf._blf_rows, pid._pid_rows)
for f in loops:
    for sig, ov in f.overloads.items():
        name = ov.fndesc.mangled_name
        body = next(d for d in f.inspect_llvm(sig).split("\ndefine") if "@" + name + "(" in d.split("\n")[0])
        counts = collections.Counter(re.findall(r"call void @NRT_incref\(ptr (?:nonnull )?(%[\w.]+)\)", body))
        print("LOOP", f.__name__, ov.fndesc.qualname, max(counts.values(), default=0))
"""


@pytest.mark.slow
def test_batch_loops_count_each_array_at_most_once(tmp_path):
    env = {**os.environ, "NUMBA_DISABLE_CACHE": "1", "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True, env=env).stdout
    rows = [line.split() for line in out.splitlines() if line.startswith("LOOP")]
    assert len(rows) == 7, out  # every loop variant was compiled and read
    for _, name, qualname, most in rows:
        assert int(most) <= 1, f"{name} ({qualname}) counts an array {most} times: once per env"
