"""The result tables of the README and the docs, generated from the shipped JSON files.

A generated table sits between two markers in a Markdown file::

    <!-- table: v1-scripted -->
    | tier | method | ... |
    <!-- /table -->

``python -m baselines.tables`` rewrites every such block of ``README.md`` and
``docs/*.md`` from its source (:data:`TABLES`: ``docs/figures/benchmark/<tier>/benchmark.json``
of ``exo-gym benchmark``, ``docs/figures/seeds/<tier>/aggregate.json`` of ``exo-gym
aggregate``); ``--check`` only reports the blocks that differ (exit status 1), which the
test suite runs, so a table cannot drift from its data.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"

__all__ = ["TABLES", "benchmark_table", "main", "seeds_table", "update"]

_BLOCK = re.compile(r"(<!-- table: (?P<name>[\w.-]+) -->\n)(?P<body>.*?)(<!-- /table -->)", re.S)


def _bench(tier: str) -> dict[str, Any]:
    return json.loads((FIGURES / "benchmark" / tier / "benchmark.json").read_text())


def _gap_cells(s: dict[str, Any], privileged: bool) -> str:
    if privileged:
        return "(bound) | (bound)"
    vg, rr = s.get("violation_gap_to_bound"), s.get("rmse_ratio_to_bound")
    if vg is None or rr is None:
        return "– | –"
    return f"{vg:+.4f} | {rr:.2f}" if rr < 10 else f"{vg:+.4f} | {rr:.1f}"


def benchmark_table(tiers: list[str], bold_best: bool = True) -> str:
    """Every method of each tier's shipped ``benchmark.json``: RMSE, CVaR-10, violation, success, termination.

    With a privileged row (``oracle``) in any of the tiers, two more columns: each method's
    violation fraction minus the bound's, and its RMS error over the bound's ("–" in a tier
    without a bound). The best method (lowest RMS error, the bound excluded) is in bold.
    """
    from baselines.benchmark import PRIVILEGED_BUDGET

    data = {tier: _bench(tier)["summary"] for tier in tiers}
    with_gap = any(s.get("budget") == PRIVILEGED_BUDGET for summary in data.values() for s in summary.values())
    head = (
        "| tier | method | budget | RMS e [mm] | CVaR-10 RMSE [mm] | violation fraction | success rate | terminated |"
    )
    rule = "|---|---|---|---|---|---|---|---|"
    if with_gap:
        head += " violation fraction − bound's | RMS e / bound's |"
        rule += "---|---|"
    lines = [head, rule]
    for tier, summary in data.items():
        methods = [n for n in summary if summary[n].get("budget") != PRIVILEGED_BUDGET]
        best = min(methods, key=lambda n: summary[n]["rmse_m"]) if bold_best and methods else None
        for name, s in summary.items():
            b = "**" if name == best else ""
            privileged = s.get("budget") == PRIVILEGED_BUDGET
            line = (
                f"| {tier} | {b}{name}{b} | {s.get('budget', '')} | {b}{s['rmse_m'] * 1e3:.3f}{b} "
                f"| {s['rmse_cvar10_m'] * 1e3:.3f} | {s['violation_fraction']:.4f} | {s['success_rate']:.2f} "
                f"| {s['terminated_fraction']:.2f} |"
            )
            if with_gap:
                line += f" {_gap_cells(s, privileged)} |"
            lines.append(line)
    return "\n".join(lines)


def seeds_table(tier: str) -> str:
    """The ``exo-gym aggregate`` table of ``docs/figures/seeds/<tier>/aggregate.json``."""
    from baselines.aggregate import format_table

    data = json.loads((FIGURES / "seeds" / tier / "aggregate.json").read_text())
    return format_table(data["summary"])


#: Block name -> the function that renders it.
TABLES: dict[str, Callable[[], str]] = {
    "v1-scripted": lambda: benchmark_table(["realistic-v1", "harsh-v1", "harsh-v2"]),
    "v0-tiers": lambda: benchmark_table(["realistic", "harsh"]),
    "seeds-harsh-v1": lambda: seeds_table("harsh-v1"),
    "seeds-realistic-v1": lambda: seeds_table("realistic-v1"),
}


def update(path: Path, check: bool = False) -> list[str]:
    """Rewrite the generated blocks of ``path`` (or only list the stale ones with ``check``); their names."""
    text = path.read_text(encoding="utf-8")
    stale: list[str] = []

    def render(m: re.Match) -> str:
        name = m["name"]
        if name not in TABLES:
            raise ValueError(f"{path}: unknown table {name!r}; known: {', '.join(TABLES)}")
        body = TABLES[name]() + "\n"
        if body != m["body"]:
            stale.append(name)
        return m.group(1) + body + m.group(4)

    new = _BLOCK.sub(render, text)
    if stale and not check:
        path.write_text(new, encoding="utf-8")
    return stale


def main(argv: list[str] | None = None) -> int:
    """``python -m baselines.tables [--check]``."""
    p = argparse.ArgumentParser(prog="python -m baselines.tables", description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="report stale tables (exit 1), change nothing")
    a = p.parse_args(argv)
    stale = {}
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        names = update(path, check=a.check)
        if names:
            stale[path.relative_to(ROOT)] = names
    for path, names in stale.items():
        print(f"{path}: {'stale' if a.check else 'rewrote'} {', '.join(names)}")
    return 1 if a.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
