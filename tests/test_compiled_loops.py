"""The compiled batch loops keep no reference count per env.

numba keeps an atomic reference-count pair on an array for each view of it, or each array
passed to an inlined helper, that it cannot prove short-lived (one that lives across a
called function or a loop of the helper). In a batch loop that pair runs once per env, and
the two threads of a threaded loop contend for the same count: the BLF loop with three such
arrays ran at 68 ns an env against 47 without. Here each loop's own machine function is read
(its LLVM IR, compiled afresh in a child process with the cache off): an array may be
counted only where the function starts (its entry and numba's first bytecode block, ``B0``:
once a call, for the loop's own arguments and the arrays it names; at most twice), never in
a block past that, which may run once per env.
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
venv = gym.make_vec(exo_gym.ENV_ID, num_envs=k.LANES_FROM, vectorization_mode="vector_entry_point")
venv.reset(seed=0)
venv.step(np.zeros((k.LANES_FROM, 1), np.float32))  # the loop over lanes of envs
loops = (
    k._reset_rows, k._ideal_reset_rows, k._step_rows, k._ideal_step_rows, k._ideal_env_step_rows, k._chain_step_rows,
    blf._blf_rows, pid._pid_rows,
)
for f in loops:
    for sig, ov in f.overloads.items():
        name = ov.fndesc.mangled_name
        body = next(d for d in f.inspect_llvm(sig).split("\ndefine") if "@" + name + "(" in d.split("\n")[0])
        entry, rest = collections.Counter(), collections.Counter()
        label = "B0"  # the function's entry block has no label; numba names its first bytecode block B0
        for line in body.split("\n")[1:]:
            if re.match(r"^[\w.\"]+:", line):
                label = line.split(":")[0]
            m = re.search(r"call void @NRT_incref\(ptr (?:nonnull )?(%[\w.]+)\)", line)
            if m:
                (entry if label == "B0" or label.startswith("B0.") else rest)[m.group(1)] += 1
        print("LOOP", f.__name__, ov.fndesc.qualname, max(entry.values(), default=0), max(rest.values(), default=0))
"""


@pytest.mark.slow
def test_batch_loops_count_each_array_at_most_once(tmp_path):
    env = {**os.environ, "NUMBA_DISABLE_CACHE": "1", "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True, env=env).stdout
    rows = [line.split() for line in out.splitlines() if line.startswith("LOOP")]
    assert len(rows) == 8, out  # every loop variant was compiled and read
    for _, name, qualname, at_entry, inside in rows:
        assert int(inside) == 0, f"{name} ({qualname}) counts an array {inside} times past its entry: once per env"
        assert int(at_entry) <= 2, f"{name} ({qualname}) counts an array {at_entry} times on entry"
