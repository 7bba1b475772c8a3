"""``exo-gym benchmark``: every controller and pretrained agent on the same held-out scenarios.

Writes ``benchmark.json`` (aggregates over all steps, as ``evaluate``, plus mean and
standard deviation across seeds of each per-seed metric), ``benchmark.md`` (the table,
with each agent's training budget) and two figures: RMSE and violation bars, and one
episode's tracking-error overlay of all methods.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["METRICS", "format_benchmark_table", "run_benchmark"]

#: Per-seed metrics summarised as mean +- std across seeds.
METRICS: tuple[str, ...] = ("rmse_m", "max_abs_error_m", "violation_fraction", "terminated", "u_rms")


def summarise(result: dict[str, Any]) -> dict[str, Any]:
    """Aggregate (all steps) and mean/std across seeds of one policy's evaluation."""
    per = result["per_seed"]
    out: dict[str, Any] = {
        k: result[k] for k in ("rmse_m", "max_abs_error_m", "violation_fraction", "terminated_fraction", "u_rms")
    }
    for key in METRICS:
        vals = np.array([float(p[key]) for p in per])
        out[f"{key}_mean"] = float(vals.mean())
        out[f"{key}_std"] = float(vals.std(ddof=1)) if vals.size > 1 else 0.0
    return out


def _budget(name: str) -> str:
    try:
        from train.agents import PRETRAINED, read_record
    except ImportError:  # pragma: no cover - train ships with the package
        return "-"
    if name not in PRETRAINED:
        return "scripted"
    try:
        rec = read_record(name)
    except FileNotFoundError:
        return "-"
    return f"{rec['timesteps']:,} steps, {rec['wall_clock_s'] / 60:.1f} min"


def format_benchmark_table(summary: dict[str, dict[str, Any]], seeds: list[int]) -> str:
    """Markdown table: mean +- std across seeds (errors in mm)."""

    def pm(s: dict[str, Any], key: str, scale: float = 1.0, digits: int = 4) -> str:
        return f"{s[key + '_mean'] * scale:.{digits}f} ± {s[key + '_std'] * scale:.{digits}f}"

    lines = [
        f"Random scenario, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} episodes of up to 10 s); mean ± std across seeds.",
        "",
        "| method | training budget | RMSE [mm] | max abs e [mm] | violation fraction | terminated | RMS u |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        lines.append(
            f"| {name} | {_budget(name)} | {pm(s, 'rmse_m', 1e3)} | {pm(s, 'max_abs_error_m', 1e3, 3)} | "
            f"{pm(s, 'violation_fraction', 1.0, 5)} | {pm(s, 'terminated', 1.0, 2)} | {pm(s, 'u_rms', 1.0, 1)} |"
        )
    return "\n".join(lines)


def bar_figure(summary: dict[str, dict[str, Any]], path: Path) -> Path:
    """RMSE and violation-fraction bars (mean across seeds; error bars one std, clipped at 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(names))
    for ax, key, scale, label in (
        (axes[0], "rmse_m", 1e3, "RMSE per episode [mm]"),
        (axes[1], "violation_fraction", 1.0, "violation fraction"),
    ):
        mean = np.array([summary[n][key + "_mean"] for n in names]) * scale
        std = np.array([summary[n][key + "_std"] for n in names]) * scale
        ax.bar(x, mean, yerr=[np.minimum(std, mean), std], capsize=3, color="tab:blue")
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.set_yscale("symlog", linthresh=1e-3 if key == "rmse_m" else 1e-4)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def overlay_figure(overlay: dict[str, dict[str, Any]], path: Path) -> Path:
    """Tracking error of every method on one episode (the first benchmark seed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    for name, rec in overlay.items():
        ax.plot(rec["t"], rec["error"] * 1e3, lw=0.7, alpha=0.8, label=name)
    k_c = next(iter(overlay.values()))["k_c"] * 1e3
    ax.axhline(k_c, color="k", ls="--", lw=0.8)
    ax.axhline(-k_c, color="k", ls="--", lw=0.8)
    ax.set_ylim(-3 * k_c, 3 * k_c)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [mm]")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_benchmark(names: list[str], seeds: list[int], out: Path, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``names`` on the random scenario with ``seeds``; write the outputs to ``out``."""
    from baselines.cli import _make_env, _policy, evaluate
    from baselines.runner import run_episode

    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, dict[str, Any]] = {}
    results: dict[str, Any] = {}
    overlay: dict[str, dict[str, Any]] = {}
    for name in names:
        res = evaluate(name, "random", seeds, progress=progress)
        results[name] = res
        summary[name] = summarise(res)
        env = _make_env("random", None)
        overlay[name] = run_episode(_policy(name, env), env, seed=seeds[0])
        env.close()
    payload = {
        "scenario": "random",
        "seeds": seeds,
        "summary": summary,
        "per_seed": {n: r["per_seed"] for n, r in results.items()},
        "budgets": {n: _budget(n) for n in names},
    }
    (out / "benchmark.json").write_text(
        json.dumps(payload, indent=2, default=lambda o: None if isinstance(o, float) and math.isnan(o) else o)
    )
    table = format_benchmark_table(summary, seeds)
    (out / "benchmark.md").write_text(table + "\n")
    bar_figure(summary, out / "benchmark_bars.png")
    overlay_figure(overlay, out / "benchmark_overlay.png")
    return {"summary": summary, "table": table}
