r"""Train one recipe over several training seeds, the seeds handed out by a shared Optuna study.

    python -m train.seeds --algo ppo --env exo_gym/ExoKneeEHA-Harsh-v1 --seeds 5 \\
        --storage runs/seeds.log -f runs/ppo-harsh-v1

Every worker (this command, started on any number of machines that share the storage: a
journal file on a shared filesystem, an SQLite file, or an RDB URL) loads the study
``seeds-<algo>-<env>``, which holds one enqueued trial per seed index k = 0 .. n-1, and
takes the next waiting one until none is left. Seed index k trains with ``--seed
base + 100 k`` (default base 200000; training env i of the run resets first with that
seed + i, so runs with up to 100 envs draw disjoint scenario seeds), in its own run folder
``<-f>/seed_<k>``, as ``python -m train`` in a subprocess (its output in
``<-f>/seed_<k>.log``). The trial's value is the best mean evaluation reward of the run
(seeds 5000-5009); its user attributes hold the seed and the run folder. Arguments this
command does not know go to ``python -m train`` unchanged (``-n``, ``-params``, ...).

A worker that dies leaves its trial RUNNING; ``--retry-running`` (given to one worker when
no other is alive) re-queues such seeds. ``--list`` prints the study's seeds and states.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import optuna

__all__ = ["SEED_STRIDE", "main", "run_folder", "seed_of", "study_name"]

#: Training seeds of consecutive seed indices differ by this much (up to 100 envs per run).
SEED_STRIDE = 100


def study_name(algo: str, env: str) -> str:
    """The study that hands out the seeds of ``algo`` on ``env``."""
    return f"seeds-{algo}-{env.replace('/', '-')}"


def seed_of(index: int, base: int) -> int:
    """The ``--seed`` of seed index ``index``."""
    return base + SEED_STRIDE * index


def run_folder(folder: Path, index: int) -> Path:
    """The log folder (``-f``) of seed index ``index``."""
    return folder / f"seed_{index}"


def _storage(url: str) -> Any:
    if url.endswith(".log"):
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        Path(url).parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(url))
    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    return url


def load_study(storage: str, name: str, n_seeds: int) -> optuna.Study:
    """The seed study, created with one enqueued trial per seed index if new (idempotent)."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    store = _storage(storage)
    try:  # creating a study is atomic in every storage: only its creator enqueues the seeds
        study = optuna.create_study(storage=store, study_name=name, direction="maximize")
    except optuna.exceptions.DuplicatedStudyError:
        return optuna.load_study(storage=store, study_name=name)
    for k in range(n_seeds):
        study.enqueue_trial({"seed_index": k})
    return study


def _best_eval(run: Path) -> float:
    """The best mean evaluation reward of a zoo run folder (``evaluations.npz``), NaN if none."""
    files = sorted(run.rglob("evaluations.npz"))
    if not files:
        return float("nan")
    return float(np.load(files[-1])["results"].mean(axis=1).max())


def _retry_running(study: optuna.Study) -> list[int]:
    """Re-queue the seed indices of RUNNING trials (their workers died); returns them."""
    again = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study._storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
        k = int(t.params.get("seed_index", t.system_attrs.get("fixed_params", {}).get("seed_index", -1)))
        if k >= 0:
            study.enqueue_trial({"seed_index": k})
            again.append(k)
    return again


def _describe(study: optuna.Study) -> str:
    lines = []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        k = t.params.get("seed_index", t.system_attrs.get("fixed_params", {}).get("seed_index"))
        value = "" if t.value is None else f"  best eval reward {t.value:.1f}"
        lines.append(f"trial {t.number}: seed index {k}  {t.state.name}{value}  {t.user_attrs.get('run', '')}")
    return "\n".join(lines) or "(no trials)"


def work(study: optuna.Study, n_seeds: int, base: int, folder: Path, algo: str, env: str, extra: list[str]) -> int:
    """Train waiting seeds until none is left; returns how many this worker trained."""
    done = 0
    while study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,)):
        trial = study.ask()
        if (
            "fixed_params" not in study._storage.get_trial(trial._trial_id).system_attrs
        ):  # another worker took the last waiting seed first
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            break
        k = trial.suggest_int("seed_index", 0, max(n_seeds - 1, 0))
        taken = optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.COMPLETE
        if any(
            t.params.get("seed_index") == k and t.number != trial.number for t in study.get_trials(False, states=taken)
        ):
            study.tell(trial, state=optuna.trial.TrialState.FAIL)  # queued twice (by hand): train it once
            continue
        seed, log_folder = seed_of(k, base), run_folder(folder, k)
        trial.set_user_attr("seed", seed)
        trial.set_user_attr("run", str(log_folder))
        print(f"[{study.study_name}] seed index {k}: python -m train --seed {seed} -f {log_folder}", flush=True)
        argv = ["--algo", algo, "--env", env, "--seed", str(seed), "-f", str(log_folder), *extra]
        log = folder / f"seed_{k}.log"
        folder.mkdir(parents=True, exist_ok=True)
        with open(log, "w") as out:
            rc = subprocess.call([sys.executable, "-m", "train", *argv], stdout=out, stderr=subprocess.STDOUT)
        if rc != 0:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            tail = log.read_text().strip().splitlines()[-1:] or [""]
            print(f"[{study.study_name}] seed index {k} failed (exit {rc}; {log}): {tail[0]}", file=sys.stderr)
            return -1
        value = _best_eval(log_folder)
        study.tell(
            trial,
            value if np.isfinite(value) else None,
            state=None if np.isfinite(value) else optuna.trial.TrialState.FAIL,
        )
        print(f"[{study.study_name}] seed index {k} done: best eval reward {value:.1f}", flush=True)
        done += 1
    return done


def main(argv: list[str] | None = None) -> int:
    """``python -m train.seeds``: 0 when no seed is left, 1 if a run failed, 2 on a storage that cannot work."""
    p = argparse.ArgumentParser(prog="python -m train.seeds", description=__doc__.splitlines()[0], allow_abbrev=False)
    p.add_argument("--algo", default="ppo")
    p.add_argument("--env", required=True, help="an exo_gym env ID, e.g. exo_gym/ExoKneeEHA-Harsh-v1")
    p.add_argument("--seeds", type=int, default=5, help="number of training seeds (default 5)")
    p.add_argument("--base-seed", type=int, default=200_000, help="--seed of seed index 0 (default 200000)")
    p.add_argument("--storage", required=True, help="journal file (*.log), sqlite:///FILE or an RDB URL")
    p.add_argument("--study-name", default=None, help="default: seeds-<algo>-<env>")
    p.add_argument("-f", "--log-folder", default="logs/seeds", type=Path, help="folder of the runs")
    p.add_argument("--retry-running", action="store_true", help="re-queue seeds whose worker died")
    p.add_argument("--list", action="store_true", help="print the study's seeds and exit")
    a, extra = p.parse_known_args(argv)
    if a.seeds < 1:
        p.error(f"--seeds {a.seeds}: expected a positive number of training seeds")
    if a.base_seed < 100_000:
        p.error(f"--base-seed {a.base_seed}: training seeds must be >= 100000 (docs/training.md)")
    if any(x in extra for x in ("--seed", "-f", "--log-folder", "--algo", "--env")):
        p.error("--seed and the log folder are set per seed by this command; give --base-seed and -f instead")
    name = a.study_name or study_name(a.algo, a.env)
    try:
        study = load_study(a.storage, name, a.seeds)
    except Exception as exc:  # noqa: BLE001 - one line for a storage that cannot work
        print(f"error: --storage {a.storage}: {type(exc).__name__}: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    if a.list:
        print(_describe(study))
        return 0
    if a.retry_running:
        print(f"re-queued seed indices {_retry_running(study)}")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if "--num-threads" not in extra:
        extra = [*extra, "--num-threads", "1"]  # one core per run: two workers share a 2-core machine
    n = work(study, a.seeds, a.base_seed, a.log_folder, a.algo, a.env, extra)
    if n < 0:
        return 1
    print(f"[{name}] this worker trained {n} seed(s); the study:\n{_describe(study)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
