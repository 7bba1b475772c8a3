"""The ``exo-gym benchmark`` command on a short run."""

import json

from baselines.cli import main


def test_benchmark_writes_table_json_and_figures(tmp_path, capsys):
    rc = main(
        ["benchmark", "--seeds", "1000-1001", "--controllers", "pid", "blf-ftc", "--out", str(tmp_path), "--quiet"]
    )
    assert rc == 0
    data = json.loads((tmp_path / "benchmark.json").read_text())
    assert set(data["summary"]) == {"pid", "blf-ftc"}
    s = data["summary"]["blf-ftc"]
    for key in ("rmse_m", "violation_fraction", "terminated_fraction", "u_rms", "rmse_m_mean", "rmse_m_std"):
        assert key in s
    assert s["rmse_m"] < data["summary"]["pid"]["rmse_m"], "blf-ftc tracks better than pid"
    md = (tmp_path / "benchmark.md").read_text()
    assert "| blf-ftc |" in md and "| pid |" in md
    assert (tmp_path / "benchmark_bars.png").stat().st_size > 1000
    assert (tmp_path / "benchmark_overlay.png").stat().st_size > 1000
    assert "blf-ftc" in capsys.readouterr().out
