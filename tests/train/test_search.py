"""Hyperparameter search through the zoo's ``-optimize``: search spaces, shared studies, killed workers, Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from zoo_helpers import HAS_ZOO  # noqa: E402

if not HAS_ZOO:
    pytest.skip("needs the [train] extra", allow_module_level=True)

import optuna
from optuna.trial import TrialState
from zoo_helpers import ENV_NAME, FAST_EVAL, popen_train, run_train, tiny_conf


def _search():
    """train.search (imports rl_zoo3, and installs the search spaces: call it inside a test)."""
    import train.search

    return train.search


def _optimize_args(tmp_path, algo, storage, n_trials, budget, seed=100000):
    """Workers of one study need distinct seeds: the zoo seeds the sampler with --seed."""
    conf = tiny_conf(tmp_path, algo)
    return ["--algo", algo, "-optimize", "-conf", str(conf), "--storage", storage, "--study-name", "s",
            "--n-trials", str(n_trials), "-n", str(budget), "--n-evaluations", "1", "--sampler", "random",
            "--pruner", "none", *FAST_EVAL, "--seed", str(seed)]  # fmt: skip


def test_search_spaces_are_the_residual_ones_and_convert_to_model_kwargs():
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    search = _search()
    sample_offpolicy, sample_onpolicy = search.sample_offpolicy, search.sample_onpolicy
    assert HYPERPARAMS_SAMPLER["ppo"] is sample_onpolicy and HYPERPARAMS_CONVERTER["sac"] is search.convert
    study = optuna.create_study()
    t = study.ask()
    off = HYPERPARAMS_SAMPLER["sac"](t, 1, 1, {})
    assert 1e-5 <= off["learning_rate"] <= 1e-3 and off["gradient_steps"] == off["train_freq"]
    assert off["policy_kwargs"]["net_arch"][0] in (64, 128, 256) and "tau" in off
    assert "tau" not in sample_offpolicy(study.ask(), algo="crossq")
    on = sample_onpolicy(optuna.create_study().ask(), 1, 4, {})
    assert on["policy_kwargs"]["log_std_init"] in (-3.0, -2.0, -1.0) and on["batch_size"] <= on["n_steps"] * 4


def test_rdb_storage_gets_a_heartbeat_journal_stays(tmp_path, monkeypatch):
    monkeypatch.setenv("EXO_GYM_HEARTBEAT", "7")
    heartbeat_storage = _search().heartbeat_storage
    s = heartbeat_storage(f"sqlite:///{tmp_path}/sub/db.sqlite")
    assert isinstance(s, optuna.storages.RDBStorage) and s.get_heartbeat_interval() == 7
    assert (tmp_path / "sub").is_dir()
    assert heartbeat_storage(str(tmp_path / "j.log")) == str(tmp_path / "j.log") and heartbeat_storage(None) is None


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_two_workers_share_one_study(tmp_path, backend):
    storage = f"sqlite:///{tmp_path}/study.db" if backend == "sqlite" else str(tmp_path / "study.log")
    workers = [
        popen_train(_optimize_args(tmp_path, "sac", storage, 2, 150, seed), tmp_path) for seed in (100000, 100001)
    ]
    assert [w.wait(timeout=300) for w in workers] == [0, 0], (tmp_path / "worker_0.log").read_text()[-2000:]
    if backend == "journal":
        storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    trials = optuna.load_study(study_name="s", storage=storage).trials
    assert sorted(t.number for t in trials) == [0, 1, 2, 3]  # distinct numbers, none lost
    assert all(t.state == TrialState.COMPLETE and t.value > 0 for t in trials)
    assert len({t.params["learning_rate"] for t in trials}) == 4


@pytest.mark.slow
def test_a_killed_worker_leaves_a_failed_retried_trial_and_the_other_goes_on(tmp_path):
    storage = f"sqlite:///{tmp_path}/study.db"
    env = {"EXO_GYM_HEARTBEAT": "1"}
    victim = popen_train(_optimize_args(tmp_path, "sac", storage, n_trials=5, budget=2000), tmp_path, env)
    # the other worker detects the stale trial when it starts its next one, so its trials must outlast
    # the heartbeat grace period (2 s); with 300 steps one fresh-clone CI run ended with no failed trial,
    # probably because all three fitted within it
    other = popen_train(_optimize_args(tmp_path, "sac", storage, 3, 1500, seed=100001), tmp_path, env)
    study, deadline = None, time.time() + 240
    while time.time() < deadline:  # wait until both workers run a trial
        time.sleep(0.5)
        try:
            study = optuna.load_study(study_name="s", storage=storage)
        except KeyError:
            continue
        if len(study.get_trials(states=(TrialState.RUNNING,))) == 2:
            break
    else:
        pytest.fail("the two workers never ran trials at the same time")
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    assert other.wait(timeout=300) == 0, (tmp_path / "worker_1.log").read_text()[-2000:]
    trials = optuna.load_study(study_name="s", storage=storage).trials  # still loads: not corrupted
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert len(failed) == 1 and not [t for t in trials if t.state == TrialState.RUNNING]
    retried = [t for t in trials if t.system_attrs.get("failed_trial") == failed[0].number]
    # the retry re-uses every parameter the killed trial had sampled; a worker killed while
    # still sampling leaves fewer, and the retry samples the rest afresh
    assert len(retried) == 1 and failed[0].params.items() <= retried[0].params.items()
    assert len([t for t in trials if t.state == TrialState.COMPLETE]) >= 3
    assert len({t.number for t in trials}) == len(trials)


@pytest.mark.slow
def test_ctrl_c_during_training_saves_the_model(tmp_path):
    conf = tiny_conf(tmp_path, "sac")
    proc = popen_train(["--algo", "sac", "-n", "1000000", "-conf", str(conf), *FAST_EVAL], tmp_path)
    log = tmp_path / "worker_0.log"
    deadline = time.time() + 120
    while "Log path" not in log.read_text() and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(3)  # inside model.learn
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 0, log.read_text()[-2000:]
    assert (tmp_path / "logs" / "sac" / f"{ENV_NAME}_1" / f"{ENV_NAME}.zip").exists()
    # rl_zoo3.enjoy reads the run folder (config.yml's env_wrapper rebuilds the residual env)
    enjoy = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "sac", "--env", "exo_gym/ExoKneeEHA-v0", "--gym-packages",
             "exo_gym", "-f", "logs", "--exp-id", "1", "-n", "30", "--no-render", "--deterministic", "--num-threads", "1"]  # fmt: skip
    proc = subprocess.run(enjoy, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and f"{ENV_NAME}_1/{ENV_NAME}.zip" in proc.stdout, proc.stderr[-2000:]


@pytest.mark.slow  # a search in a child process, about 45 s
def test_optimize_without_storage_defaults_to_sqlite_under_the_log_folder(tmp_path):
    args = _optimize_args(tmp_path, "ppo", "x", n_trials=1, budget=128)
    i = args.index("--storage")
    del args[i : i + 4]  # no --storage, no --study-name
    proc = run_train(args, tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    study = optuna.load_study(
        study_name="ppo-exo_gym-ExoKneeEHA-v0", storage=f"sqlite:///{tmp_path}/logs/ppo/optuna.db"
    )
    assert [t.state for t in study.trials] == [TrialState.COMPLETE]


def test_a_ppo_search_with_a_tiny_budget_evaluates_once_after_the_first_rollout(tmp_path, monkeypatch, capsys):
    import numpy as np

    from train.__main__ import main

    monkeypatch.chdir(tmp_path)
    args = _optimize_args(tmp_path, "ppo", f"sqlite:///{tmp_path}/s.db", 1, 100)
    assert main([*args, "--optimization-log-path", str(tmp_path / "opt")]) == 0
    steps = np.load(tmp_path / "opt" / "trial_0" / "evaluations.npz")["timesteps"]
    n_steps = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path}/s.db").trials[0].params["n_steps"]
    assert list(steps) == [2 * n_steps]  # the tiny recipe's 2 envs, one whole rollout, one evaluation
    assert f"whole rollouts of n_steps={n_steps}" in capsys.readouterr().out
