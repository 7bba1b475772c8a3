"""train.seeds: seeds handed out by a shared Optuna study (training replaced by a stub that writes its result)."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from zoo_helpers import HAS_ZOO  # noqa: E402

if not HAS_ZOO:
    pytest.skip("needs the [train] extra", allow_module_level=True)

from train import seeds


@pytest.fixture
def trained(monkeypatch):
    """``python -m train`` replaced by a stub: records the seed, writes an evaluations.npz whose reward is the seed."""
    calls: list[list[str]] = []
    lock = threading.Lock()

    def fake_call(cmd, stdout=None, stderr=None):
        argv = cmd[3:]
        seed, folder = int(argv[argv.index("--seed") + 1]), Path(argv[argv.index("-f") + 1])
        with lock:
            calls.append(argv)
        run = folder / "ppo" / "exo_gym-ExoKneeEHA-Harsh-v1_1"
        run.mkdir(parents=True)
        np.savez(run / "evaluations.npz", results=np.full((2, 10), float(seed)))
        return 0

    monkeypatch.setattr(seeds.subprocess, "call", fake_call)
    return calls


def test_two_workers_on_one_journal_share_the_seeds_without_repeating_one(tmp_path, trained, capsys):
    storage = str(tmp_path / "seeds.log")
    args = ["--env", "exo_gym/ExoKneeEHA-Harsh-v1", "--seeds", "5", "--storage", storage, "-f", str(tmp_path / "runs")]
    workers = [threading.Thread(target=seeds.main, args=(args,)) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    trained_seeds = sorted(int(a[a.index("--seed") + 1]) for a in trained)
    assert trained_seeds == [200000, 200100, 200200, 200300, 200400]  # each seed once, none lost
    assert all("--num-threads" in a for a in trained)
    capsys.readouterr()
    assert seeds.main([*args, "--list"]) == 0
    listing = capsys.readouterr().out
    assert listing.count("COMPLETE") == 5 and "best eval reward 200400.0" in listing
    assert seeds.main(args) == 0 and len(trained) == 5  # nothing left: a late worker trains nothing


def test_a_dead_workers_seed_is_requeued_with_retry_running(tmp_path, trained):
    import optuna

    storage = str(tmp_path / "seeds.log")
    study = seeds.load_study(storage, seeds.study_name("ppo", "exo_gym/ExoKneeEHA-Harsh-v1"), 2)
    study.ask()  # a worker took seed index 0 and died
    args = ["--env", "exo_gym/ExoKneeEHA-Harsh-v1", "--seeds", "2", "--storage", storage, "-f", str(tmp_path / "r")]
    assert seeds.main(args) == 0 and [a[a.index("--seed") + 1] for a in trained] == ["200100"]
    assert seeds.main([*args, "--retry-running"]) == 0
    assert [a[a.index("--seed") + 1] for a in trained] == ["200100", "200000"]
    states = [t.state for t in study.get_trials()]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--seeds", "0"], "--seeds 0"), (["--base-seed", "5"], "--base-seed 5"), (["--seed", "3"], "per seed")],
)
def test_bad_arguments_are_named(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit) as exc:
        seeds.main(["--env", "exo_gym/ExoKneeEHA-Harsh-v1", "--storage", str(tmp_path / "s.log"), *extra])
    assert exc.value.code == 2 and message in capsys.readouterr().err
