"""Tiny versions of the shipped zoo YAML files, and a subprocess runner of ``python -m train``.

``import rl_zoo3`` replaces Gymnasium's ``TimeLimit`` process-wide (``rl_zoo3/gym_patches.py``:
``truncated`` is False when an episode terminates at the limit). pytest imports every test
module before it runs any test, so the train tests import rl_zoo3 (and ``train.search``,
which imports it) only inside their tests: otherwise the patch is in place while the
exo_gym and baselines tests run (``tests/conftest.py`` checks that it is not).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
from pathlib import Path

import yaml

#: Whether the [train] extra is installed (found without importing it).
HAS_ZOO = importlib.util.find_spec("rl_zoo3") is not None

ROOT = Path(__file__).resolve().parents[2]
HYPERPARAMS = ROOT / "train" / "hyperparams"
ENV_ID = "exo_gym/ExoKneeEHA-v0"
ENV_NAME = "exo_gym-ExoKneeEHA-v0"
#: Short evaluation episodes (100 ticks) keep an evaluation of the 10 seeds cheap.
FAST_EVAL = ["--eval-env-kwargs", "max_episode_steps:100", "--num-threads", "1", "--seed", "100000"]


def shipped_entry(algo: str) -> dict:
    """The shipped YAML entry of ``algo`` (its ``default`` entry: the same recipe for every tier)."""
    return yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text())["default"]


def tiny_conf(tmp_path: Path, algo: str, **override) -> Path:
    """The shipped recipe of ``algo`` with a tiny budget, as a zoo YAML file for ``ENV_ID``."""
    hp = shipped_entry(algo)
    hp["env_kwargs"] = {"max_episode_steps": 400}
    if "buffer_size" in hp:
        hp.update(buffer_size=5000, learning_starts=50)
        hp["callback"] = [
            {"train.callbacks.ResidualInit": {"initial_log_std": -3.0, "warmup_steps": 100, "warmup_updates": 10}},
            "train.callbacks.ProtocolSeeds",
        ]
    else:
        hp.update(n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    hp.update(override)
    path = tmp_path / f"{algo}_tiny.yml"
    path.write_text(yaml.safe_dump({ENV_ID: hp}))
    return path


def run_train(args: list[str], cwd: Path, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """``python -m train args`` in a subprocess, one thread."""
    e = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "train", *args], cwd=cwd, env=e, capture_output=True, text=True, **kw)


def popen_train(args: list[str], cwd: Path, env: dict | None = None) -> subprocess.Popen:
    """``python -m train args`` started in the background (output to files in ``cwd``)."""
    e = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "PYTHONPATH": str(ROOT), **(env or {})}
    out = open(cwd / f"worker_{len(list(cwd.glob('worker_*.log')))}.log", "w")  # noqa: SIM115
    return subprocess.Popen(
        [sys.executable, "-m", "train", *args],
        cwd=cwd,
        env=e,
        stdout=out,
        stderr=subprocess.STDOUT,
        preexec_fn=_default_sigint,  # noqa: PLW1509 - no threads are started before the fork matters here
    )


def _default_sigint() -> None:
    """The child's SIGINT back to the default: a shell's background job (``cmd &``) starts with it
    ignored, and a Python started with SIGINT ignored installs no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def zoo_algos() -> dict:
    """rl_zoo3's algorithm registry (imports rl_zoo3: call it inside a test)."""
    from rl_zoo3.utils import ALGOS

    return ALGOS
