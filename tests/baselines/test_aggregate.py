"""Results over training seeds (baselines.aggregate): rliable's statistics on known data."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

if importlib.util.find_spec("rliable") is None:
    pytest.skip("needs the [train] extra (rliable)", allow_module_level=True)

from baselines import aggregate
from baselines.cli import main


def _result(methods: dict[str, np.ndarray]) -> dict:
    """An evaluate_runs-shaped result from runs x episodes violation fractions (RMSE = viol / 100 m)."""
    out = {"tier": "harsh-v1", "seeds": list(range(1000, 1000 + next(iter(methods.values())).shape[1])), "methods": {}}
    for n, v in methods.items():
        out["methods"][n] = {
            "runs": [f"{n}[{i}]" for i in range(len(v))],
            "per_run": [[{"seed": 1000 + j, "violation_fraction": float(x), "rmse_m": float(x) / 100,
                          "success": bool(x == 0), "terminated": False} for j, x in enumerate(row)] for row in v],
        }  # fmt: skip
    return out


def test_the_vectorised_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(0)
    for nx, ny in ((5, 1), (3, 4), (1, 1)):
        x = rng.integers(0, 4, (nx, 30)).astype(float)  # ties on purpose
        y = rng.integers(0, 4, (ny, 30)).astype(float)
        assert aggregate.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    same = rng.random((3, 20))
    assert aggregate.probability_of_improvement(same, same) == pytest.approx(0.5)


def test_iqm_intervals_and_improvement_on_known_data():
    rng = np.random.default_rng(1)
    good = np.clip(0.1 + 0.02 * rng.standard_normal((5, 100)), 0, 1)
    bad = np.clip(0.5 + 0.02 * rng.standard_normal((1, 100)), 0, 1)
    s = aggregate.summarise(_result({"bad": bad, "good": good}), base="bad", reps=300)["methods"]
    from scipy.stats import trim_mean

    assert s["good"]["violation_fraction_iqm"] == pytest.approx(trim_mean(good, 0.25, axis=None))
    lo, hi = s["good"]["violation_fraction_iqm_ci"]
    assert lo < s["good"]["violation_fraction_iqm"] < hi and hi - lo < 0.02
    assert s["bad"]["runs"] == 1 and s["bad"]["violation_fraction_iqm_ci"][1] > s["bad"]["violation_fraction_iqm_ci"][0]
    assert s["good"]["p_improvement"] == pytest.approx(1.0) and s["good"]["p_improvement_ci"][0] > 0.99
    worst = np.sort(good, axis=1)[:, -10:].mean()
    assert s["good"]["rmse_cvar10_m"] == pytest.approx(worst / 100)
    assert "p_improvement" not in s["bad"]


def test_the_pair_interval_covers_a_coin_flip_and_is_narrow_for_a_clear_winner():
    rng = np.random.default_rng(2)
    a, b = rng.random((5, 100)), rng.random((5, 100))
    lo, hi = aggregate.pair_interval(a, b, reps=400)
    assert lo < 0.5 < hi
    lo, hi = aggregate.pair_interval(a + 2.0, b, reps=100)
    assert lo == hi == 1.0
    with pytest.raises(ValueError, match="same tasks"):
        aggregate.pair_interval(a, b[:, :50])


def test_compare_gives_the_same_statistics_for_a_benchmark_and_an_aggregate(tmp_path, capsys):
    rng = np.random.default_rng(3)
    result = _result({"blf-chain": rng.random((1, 40)), "agent": rng.random((3, 40))})
    (tmp_path / "aggregate.json").write_text(json.dumps({"evaluation": result}))
    assert main(["compare", str(tmp_path), "--base", "blf-chain", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["methods"]["agent"]["runs"] == 3 and 0 <= summary["methods"]["agent"]["p_improvement"] <= 1
    with pytest.raises(SystemExit) as exc:
        main(["compare", str(tmp_path), "--base", "nosuch"])
    assert exc.value.code == 2 and "['nosuch']" in capsys.readouterr().err


def test_aggregate_refuses_what_it_cannot_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["aggregate", "--method", "no-equals-sign"])
    assert exc.value.code == 2 and "NAME=RUN_FOLDERS" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["aggregate", "--method", f"x={tmp_path}/nothing_*"])
    assert "no run folder matches" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["aggregate"])
    assert "nothing to aggregate" in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_aggregate_of_scripted_controllers_writes_table_json_and_profile(tmp_path, capsys):
    out = tmp_path / "agg"
    assert main(["aggregate", "--tier", "harsh-v1", "--controllers", "blf-chain", "pid", "--seeds", "1000-1003",
                 "--max-steps", "200", "--out", str(out), "--quiet", "--reps", "200"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "| pid | 1 |" in text and "P(improvement over blf-chain)" in text
    data = json.loads((out / "aggregate.json").read_text())
    assert data["summary"]["methods"]["pid"]["episodes"] == 4 and (out / "profile.png").stat().st_size > 1000


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_add_to_and_evaluation_files_extend_an_aggregate(tmp_path, capsys):
    """--add-to keeps an aggregate's runs; --evaluation joins `evaluate --json` files (split seeds) as one run."""
    base = ["--seeds", "1000-1003", "--max-steps", "60", "--quiet", "--reps", "200"]
    assert main(["aggregate", "--tier", "harsh-v1", "--controllers", "pid", "--out", str(tmp_path / "a"), *base]) == 0
    direct = tmp_path / "direct"
    assert main(["aggregate", "--tier", "harsh-v1", "--controllers", "blf-chain", "--out", str(direct), *base]) == 0
    capsys.readouterr()
    for part, seeds in (("x", "1000-1001"), ("y", "1002-1003")):
        assert main(["evaluate", "--controller", "blf-chain", "--tier", "harsh-v1", "--seeds", seeds,
                     "--max-steps", "60", "--json", "--quiet"]) == 0  # fmt: skip
        (tmp_path / f"{part}.json").write_text(capsys.readouterr().out)
    capsys.readouterr()
    files = f"blf-chain={tmp_path / 'y.json'},{tmp_path / 'x.json'}"
    out = tmp_path / "b"
    assert main(["aggregate", "--add-to", str(tmp_path / "a"), "--evaluation", files, "--out", str(out),
                 "--quiet", "--reps", "200"]) == 0  # fmt: skip
    merged = json.loads((out / "aggregate.json").read_text())["evaluation"]
    alone = json.loads((direct / "aggregate.json").read_text())["evaluation"]
    assert list(merged["methods"]) == ["pid", "blf-chain"]
    assert merged["methods"]["blf-chain"]["per_run"] == alone["methods"]["blf-chain"]["per_run"]  # seed order restored
    assert merged["methods"]["pid"] == json.loads((tmp_path / "a" / "aggregate.json").read_text())["evaluation"]["methods"]["pid"]  # fmt: skip
    capsys.readouterr()
    # refusals: other seeds, a method twice, options the earlier aggregate fixes, a file that is no evaluation
    with pytest.raises(SystemExit):
        main(["aggregate", "--add-to", str(out), "--evaluation", f"x={tmp_path / 'x.json'}", "--quiet"])
    assert "the tier and the seeds must be the same" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["aggregate", "--add-to", str(out), "--evaluation", files, "--quiet"])
    assert "methods in both" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["aggregate", "--add-to", str(out), "--tier", "harsh-v1", "--controllers", "pid", "--quiet"])
    assert "do not give --tier" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["aggregate", "--evaluation", f"z={out / 'aggregate.json'}", "--quiet"])
    assert "is not an evaluation" in capsys.readouterr().err


def test_the_table_labels_a_privileged_bound():
    rng = np.random.default_rng(4)
    s = aggregate.summarise(
        _result({"blf-chain": rng.random((1, 20)), "oracle": rng.random((1, 20))}), "blf-chain", 100
    )
    table = aggregate.format_table(s)
    assert "| oracle (privileged: a bound, not a method) | 1 |" in table
    # every other method's distance to the bound, in violation-fraction IQM
    assert table.splitlines()[0].endswith("| gap to oracle (violation IQM) |")
    gap = s["methods"]["blf-chain"]["violation_fraction_iqm"] - s["methods"]["oracle"]["violation_fraction_iqm"]
    row = next(line for line in table.splitlines() if line.startswith("| blf-chain |"))
    assert row.endswith(f"| {gap:+.3f} |") and abs(gap) > 1e-3
    no_bound = aggregate.format_table(aggregate.summarise(_result({"blf-chain": rng.random((1, 20))}), None, 100))
    assert "gap to" not in no_bound


def test_the_score_distribution_is_rliables_bit_for_bit():
    """The vectorised profile function gives rliable's numbers, ties at a threshold included."""
    library, _ = aggregate._rliable()
    rng = np.random.default_rng(7)
    taus = np.linspace(0.0, 1.0, 101)
    for shape in ((1, 4), (5, 100), (3, 7, 2)):
        scores = rng.random(shape)
        scores.flat[:3] = [0.0, 0.5, 1.0]  # exactly on thresholds: '>' counts them as not above
        ours = aggregate.score_distribution(scores, taus)
        assert ours.tobytes() == np.asarray(library.score_distributions(scores, taus)).tobytes(), shape
    assert aggregate.score_distribution(np.array([[0.5]]), np.array([0.4, 0.5, 0.6])).tolist() == [1.0, 0.0, 0.0]


def test_the_profile_uses_the_aggregates_resample_count(tmp_path, monkeypatch):
    """--reps sets the performance profile's bootstrap as well as the table's."""
    library, _ = aggregate._rliable()
    seen = []
    real = library.create_performance_profile

    def spy(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        seen.append(kw["reps"])
        return real(*args, **kw)

    monkeypatch.setattr(library, "create_performance_profile", spy)
    rng = np.random.default_rng(5)
    aggregate.write(
        _result({"blf-chain": rng.random((1, 6)), "pid": rng.random((2, 6))}), tmp_path, "blf-chain", reps=50
    )
    assert seen == [50]
