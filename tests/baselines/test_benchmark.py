"""The ``exo-gym benchmark`` command on a short run."""

import json

from baselines.benchmark import TABLE_COLUMNS
from baselines.cli import main


def test_benchmark_writes_table_json_and_figures(tmp_path, capsys):
    rc = main(
        ["benchmark", "--seeds", "1000-1001", "--controllers", "pid", "blf-ftc", "--out", str(tmp_path), "--quiet"]
    )
    assert rc == 0

    def no_nan(text):
        raise AssertionError(f"benchmark.json is not strict JSON: {text}")

    data = json.loads((tmp_path / "benchmark.json").read_text(), parse_constant=no_nan)
    assert set(data["summary"]) == {"pid", "blf-ftc"}
    assert data["protocol"]["tier"] == "random" and data["protocol"]["episode_steps"] == 20000
    assert data["protocol_followed"] is False  # a seed subset is not the protocol
    s = data["summary"]["blf-ftc"]
    for key, *_ in TABLE_COLUMNS:
        assert key in s, key
    for key in ("rmse_m_mean", "rmse_m_std", "u_cmd_tv_mean"):
        assert key in s
    assert s["score"] == 1.0 and data["summary"]["pid"]["score"] < 1.0
    assert s["rmse_m"] < data["summary"]["pid"]["rmse_m"], "blf-ftc tracks better than pid"
    assert [p["seed"] for p in data["per_seed"]["pid"]] == [1000, 1001]
    md = (tmp_path / "benchmark.md").read_text()
    assert "| blf-ftc |" in md and "| pid |" in md
    for _, header, *_ in TABLE_COLUMNS:  # the table's columns are the JSON names
        assert header.split(" [")[0] in md
    assert (tmp_path / "benchmark_bars.png").stat().st_size > 1000
    assert (tmp_path / "benchmark_fault.png").stat().st_size > 1000
    assert data["fault_figure"]["seed"] in (1000, 1001)
    assert "blf-ftc" in capsys.readouterr().out


def test_benchmark_paper_tier(tmp_path):
    assert (
        main(
            [
                "benchmark",
                "--tier",
                "paper",
                "--seeds",
                "1000",
                "--controllers",
                "blf",
                "--out",
                str(tmp_path),
                "--quiet",
            ]
        )
        == 0
    )
    data = json.loads((tmp_path / "benchmark.json").read_text())
    assert data["scenario"] == "paper"
    assert data["fault_figure"]["onset_s"] == 2.0  # h = 0.4 from t = 2 s
    assert data["summary"]["blf"]["fault_max_abs_error_m"] > 0


def test_a_tier_table_holds_the_controllers_and_the_agents_trained_on_that_tier(tmp_path):
    from baselines.agents import pretrained_names, pretrained_tier
    from baselines.benchmark import tier_methods
    from baselines.controllers import CONTROLLER_FACTORIES

    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "record.json").write_text('{"timesteps": 1}')
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "record.json").write_text('{"timesteps": 1, "tier": "harsh"}')
    assert pretrained_tier("old", tmp_path) == "random" and pretrained_tier("new", tmp_path) == "harsh"
    assert pretrained_tier("missing", tmp_path) == "random"
    for tier in ("paper", "random", "realistic", "harsh"):
        names = tier_methods(tier)
        assert names[: len(CONTROLLER_FACTORIES)] == list(CONTROLLER_FACTORIES) and "blf-chain" in names
        home = "random" if tier == "paper" else tier
        assert names[len(CONTROLLER_FACTORIES) :] == [n for n in pretrained_names() if pretrained_tier(n) == home]
    for name in ("residual-sac-realistic", "residual-ppo-realistic"):
        if name in pretrained_names():
            assert name in tier_methods("realistic") and name not in tier_methods("random")
    for name in ("residual-sac-harsh", "residual-ppo-harsh"):
        if name in pretrained_names():
            assert name in tier_methods("harsh") and name not in tier_methods("realistic")


# -- rows from stored results and the gap to a privileged bound ------------------------------------

import math  # noqa: E402

import pytest  # noqa: E402

from baselines.benchmark import format_benchmark_table, gap_to_bound, load_results, run_benchmark  # noqa: E402
from baselines.metrics import strict_json  # noqa: E402

#: the paper tier's fault (h = 0.4 from 2 s) inside a short episode
_SHORT = {"tier": "paper", "max_steps": 4400}


def test_the_gap_to_the_bound_on_a_hand_made_table() -> None:
    summary = {
        "pid": {"violation_fraction": 0.30, "rmse_m": 2.0e-3, "budget": "scripted"},
        "mpc": {"violation_fraction": 0.05, "rmse_m": 5.0e-4, "budget": "model-based"},
        "oracle": {"violation_fraction": 0.01, "rmse_m": 2.5e-4, "budget": "privileged: a bound, not a method"},
    }
    assert gap_to_bound(summary) == "oracle"
    assert summary["pid"]["violation_gap_to_bound"] == pytest.approx(0.29)
    assert summary["pid"]["rmse_ratio_to_bound"] == pytest.approx(8.0)
    assert summary["mpc"]["violation_gap_to_bound"] == pytest.approx(0.04)
    assert summary["mpc"]["rmse_ratio_to_bound"] == pytest.approx(2.0)
    assert summary["oracle"]["violation_gap_to_bound"] == 0.0 and summary["oracle"]["rmse_ratio_to_bound"] == 1.0
    table = format_benchmark_table(summary, "harsh-v1", [1000, 1099])
    assert "violation_gap_to_bound" in table and "rmse_ratio_to_bound" in table
    assert "| oracle | privileged: a bound, not a method |" in table and "(bound) | (bound) |" in table
    assert "| 0.29000 | 8.00 |" in table
    no_bound = {"pid": dict(summary["pid"])}
    assert gap_to_bound({"pid": {"violation_fraction": 0.3, "rmse_m": 1e-3}}) is None
    assert "gap_to_bound" not in format_benchmark_table(
        {"pid": {k: v for k, v in no_bound["pid"].items() if "bound" not in k}}, "harsh-v1", [1000]
    )
    two = {**summary, "oracle-2": dict(summary["oracle"])}
    with pytest.raises(ValueError, match="one privileged bound"):
        gap_to_bound(two)


def _stored(tmp_path, name: str, policy: str, seeds: list[int], **kw):  # noqa: ANN001, ANN202
    from baselines.evaluation import evaluate

    res = evaluate(policy, seeds=seeds, reference=None, **{**_SHORT, **kw})
    path = tmp_path / name
    path.write_text(json.dumps(strict_json(res), allow_nan=False))
    return path


def test_stored_results_must_be_the_benchmarks_seeds_and_protocol(tmp_path) -> None:  # noqa: ANN001
    a = _stored(tmp_path, "a.json", "blf", [1000])
    b = _stored(tmp_path, "b.json", "blf", [1001])
    rows = load_results([a, b], "paper", [1000, 1001], 4400)
    assert list(rows) == ["blf"] and [p["seed"] for p in rows["blf"]["per_seed"]] == [1000, 1001]
    rows = load_results({"blf-stored": [b, a]}, "paper", [1000, 1001], 4400)  # joined in the benchmark's order
    assert [p["seed"] for p in rows["blf-stored"]["per_seed"]] == [1000, 1001]
    with pytest.raises(ValueError, match=r"a\.json: seeds \[1000\] are not the benchmark's seeds"):
        load_results([a, b], "paper", [1001, 1002], 4400)
    with pytest.raises(
        ValueError, match=r"blf \(.*b\.json\): no results for 1 of the benchmark's 2 seeds \(\[1000\]\)"
    ):
        load_results([b], "paper", [1000, 1001], 4400)
    with pytest.raises(ValueError, match=r"a\.json: seed 1000 of blf is also in"):
        load_results([a, a], "paper", [1000, 1001], 4400)
    with pytest.raises(ValueError, match=r"a\.json: an evaluation of tier 'paper', the benchmark's is 'random'"):
        load_results([a], "random", [1000], 4400)
    with pytest.raises(ValueError, match=r"a\.json: episodes of 4400 periods, the benchmark's are 20000"):
        load_results([a], "paper", [1000], 20000)
    (tmp_path / "x.json").write_text('{"policy": "blf"}')
    with pytest.raises(ValueError, match=r"x\.json is not an evaluation"):
        load_results([tmp_path / "x.json"], "paper", [1000], 4400)


def test_a_benchmark_adds_stored_rows_and_keeps_earlier_ones(tmp_path) -> None:  # noqa: ANN001
    """Stored per-seed results give the same row as running the method; --add-to keeps the earlier rows."""
    seeds = [1000, 1001]
    ran = run_benchmark(["blf-ftc", "blf"], tmp_path / "ran", seeds=seeds, progress=False, **_SHORT)
    f = _stored(tmp_path, "blf.json", "blf", seeds)
    first = run_benchmark(["blf-ftc", "pid"], tmp_path / "b", seeds=seeds, progress=False, **_SHORT)
    both = run_benchmark(
        None, tmp_path / "b", seeds=seeds, progress=False, results=[f], add_to=tmp_path / "b", **_SHORT
    )
    assert list(both["summary"]) == ["blf-ftc", "pid", "blf"]
    for key in ("rmse_m", "violation_fraction", "success_rate", "score", "rmse_m_mean", "u_cmd_tv_mean"):
        assert both["summary"]["blf"][key] == ran["summary"]["blf"][key], key
        assert both["summary"]["pid"][key] == first["summary"]["pid"][key], key
    assert both["summary"]["blf"]["stored_results"] == [str(f)]
    assert (tmp_path / "b" / "benchmark_fault.png").stat().st_size > 1000
    # a stored episode this code does not reproduce is refused
    data = json.loads(f.read_text())
    for p in data["per_seed"]:
        p["rmse_m"] *= 1.01
    bad = tmp_path / "tampered.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(
        ValueError,
        match=r"blf: seed 100[01] run again gives another episode than the stored result in .*tampered\.json",
    ):
        run_benchmark(["blf-ftc"], tmp_path / "c", seeds=seeds, progress=False, results=[bad], **_SHORT)
    with pytest.raises(ValueError, match="given more than once"):
        run_benchmark(["blf-ftc", "blf"], tmp_path / "d", seeds=seeds, progress=False, results=[f], **_SHORT)
    assert math.isfinite(both["summary"]["blf"]["score"])


@pytest.mark.slow  # the command line over run_benchmark's --add-to (tested above): three benchmarks, about 23 s
def test_the_benchmark_command_adds_stored_rows(tmp_path, capsys) -> None:  # noqa: ANN001
    """exo-gym benchmark --add-to DIR --results NAME=FILE,FILE: the rows are added and the table rewritten there."""
    a = _stored(tmp_path, "a.json", "blf", [1000])
    b = _stored(tmp_path, "b.json", "blf", [1001])
    out = tmp_path / "bench"
    args = ["benchmark", "--tier", "paper", "--seeds", "1000-1001", "--max-steps", "4400", "--quiet"]
    assert main([*args, "--controllers", "blf-ftc", "--out", str(out)]) == 0
    assert main([*args, "--add-to", str(out), "--results", f"blf-stored={a},{b}"]) == 0  # a label of one's own
    assert main([*args, "--add-to", str(out), "--results", f"{a},{b}"]) == 0  # labelled by the files: blf
    data = json.loads((out / "benchmark.json").read_text())
    assert list(data["summary"]) == ["blf-ftc", "blf-stored", "blf"]
    assert data["summary"]["blf-stored"]["rmse_m"] == data["summary"]["blf"]["rmse_m"]
    md = (out / "benchmark.md").read_text()
    assert "| blf | scripted |" in md and "| blf-stored | - |" in md
    with pytest.raises(SystemExit) as exc:  # seed 1001 missing
        main([*args, "--add-to", str(out), "--results", str(a)])
    assert exc.value.code == 2
    assert "no results for 1 of the benchmark's 2 seeds" in capsys.readouterr().err


class _BatchSized:
    """pid's action nudged by the batch size: a stand-in for an SB3 agent, whose batched forward pass rounds by batch."""

    def __init__(self, env) -> None:  # noqa: ANN001
        from baselines import make_controller

        self.pid = make_controller("pid", env)

    def predict(self, obs, **kw):  # noqa: ANN001, ANN003, ANN201
        a, state = self.pid.predict(obs, **kw)
        return a + 1e-3 * obs.shape[0], state


@pytest.mark.slow
def test_add_to_reruns_an_earlier_benchmark_row_in_its_batch(tmp_path) -> None:  # noqa: ANN001
    """The fault figure's episode of a row the earlier benchmark ran is run in that run's batch when alone differs."""
    from baselines.evaluation import evaluate
    from baselines.policies import POLICIES, register_policy

    register_policy("batch-sized-pid", _BatchSized)
    try:
        seeds = [1000, 1001]
        first = run_benchmark(["blf-ftc", "batch-sized-pid"], tmp_path / "b", seeds=seeds, progress=False, **_SHORT)
        pick = first["payload"]["fault_figure"]["seed"]
        alone = evaluate("batch-sized-pid", seeds=[pick], reference=None, **_SHORT)["per_seed"][0]
        stored = next(p for p in first["payload"]["per_seed"]["batch-sized-pid"] if p["seed"] == pick)
        assert alone["rmse_m"] != stored["rmse_m"]  # alone it is another episode
        f = _stored(tmp_path, "blf.json", "blf", seeds)
        both = run_benchmark(None, tmp_path / "b", progress=False, results=[f], add_to=tmp_path / "b", **_SHORT)
        assert list(both["summary"]) == ["blf-ftc", "batch-sized-pid", "blf"]
        assert strict_json(both["summary"]["batch-sized-pid"]) == strict_json(first["summary"]["batch-sized-pid"])
        # a stored row is run alone only: the same policy's stored results from a batch of two are refused
        g = _stored(tmp_path, "bs.json", "batch-sized-pid", seeds)
        with pytest.raises(ValueError, match=r"batch-sized-pid: seed 100[01] run again gives another episode"):
            run_benchmark(["blf-ftc"], tmp_path / "c", seeds=seeds, progress=False, results=[g], **_SHORT)
    finally:
        POLICIES.pop("batch-sized-pid", None)
