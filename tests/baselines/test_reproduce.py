"""The shipped benchmark tables regenerate: scripted rows bit for bit, agent rows within their spread.

``docs/figures/benchmark/<tier>/benchmark.json`` is what the README's tables and verdicts
are computed from (``exo-gym compare``). The scripted controllers are numba code without
fast-math, the same bits on any x86-64 machine, so their rows must regenerate exactly.
The agents' rows go through torch, whose CPU kernels round differently in another
environment (docs/evaluation.md, "Reproducibility of the agents' rows"): within one
environment they are repeatable, across environments their pooled figures agree to ~1 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines.cli import main
from baselines.evaluation import evaluate
from baselines.paired import compare_methods, paired_difference

FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures" / "benchmark"


def _shipped(tier: str) -> dict:
    return json.loads((FIGURES / tier / "benchmark.json").read_text())


@pytest.mark.slow
def test_the_harsh_tables_scripted_row_regenerates_bit_for_bit():
    res = evaluate("blf-chain", "harsh", reference=None)  # the protocol: seeds 1000-1099, 10-s episodes
    shipped = _shipped("harsh")
    assert res["protocol"] and shipped["protocol_followed"]
    assert res["per_seed"] == shipped["per_seed"]["blf-chain"]


@pytest.mark.slow
def test_an_agents_pooled_figures_regenerate_within_the_cross_environment_spread():
    res = evaluate("residual-ppo-realistic", "realistic", reference=None)
    shipped = _shipped("realistic")["summary"]["residual-ppo-realistic"]
    for key in ("rmse_m", "violation_fraction", "rmse_cvar10_m"):
        assert res[key] == pytest.approx(shipped[key], rel=0.05), key


def test_an_agents_evaluation_is_repeatable_in_one_environment():
    kw = {"seeds": [1000, 1001], "max_steps": 600, "reference": None}
    a = evaluate("residual-sac-harsh", "harsh", **kw)
    b = evaluate("residual-sac-harsh", "harsh", **kw)
    assert a["per_seed"] == b["per_seed"]


def test_compare_pairs_by_seed_and_prints_the_readme_table(capsys):
    bench = _shipped("harsh")
    (row,) = compare_methods(bench, "blf-chain", ["residual-ppo-harsh"])
    per, base = bench["per_seed"]["residual-ppo-harsh"], bench["per_seed"]["blf-chain"]
    d = paired_difference([p["rmse_m"] for p in per], [p["rmse_m"] for p in base])
    assert row["d_rmse_m"] == d and d["n"] == 100
    assert d["lower"] == sum(p["rmse_m"] < q["rmse_m"] for p, q in zip(per, base, strict=True))
    assert main(["compare", str(FIGURES / "harsh"), "--base", "blf-chain", "--methods", "residual-ppo-harsh"]) == 0
    out = capsys.readouterr().out
    assert "| residual-ppo-harsh | blf-chain |" in out and f"{d['lower']}/100" in out
    with pytest.raises(SystemExit) as exc:
        main(["compare", str(FIGURES / "harsh"), "--base", "lqr"])
    assert exc.value.code == 2 and "unknown base 'lqr'" in capsys.readouterr().err
