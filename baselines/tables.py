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


def benchmark_table(tiers: list[str], bold_best: bool = True) -> str:
    """Every method of each tier's shipped ``benchmark.json``: RMSE, CVaR-10, violation, success, termination."""
    lines = [
        "| tier | method | budget | RMS e [mm] | CVaR-10 RMSE [mm] | violation fraction | success rate | terminated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for tier in tiers:
        summary = _bench(tier)["summary"]
        best = min(summary, key=lambda n: summary[n]["rmse_m"]) if bold_best else None
        for name, s in summary.items():
            b = "**" if name == best else ""
            lines.append(
                f"| {tier} | {b}{name}{b} | {s.get('budget', '')} | {b}{s['rmse_m'] * 1e3:.3f}{b} "
                f"| {s['rmse_cvar10_m'] * 1e3:.3f} | {s['violation_fraction']:.4f} | {s['success_rate']:.2f} "
                f"| {s['terminated_fraction']:.2f} |"
            )
    return "\n".join(lines)


def seeds_table(tier: str) -> str:
    """The ``exo-gym aggregate`` table of ``docs/figures/seeds/<tier>/aggregate.json``."""
    from baselines.aggregate import format_table

    data = json.loads((FIGURES / "seeds" / tier / "aggregate.json").read_text())
    return format_table(data["summary"])


#: Block name -> the function that renders it.
TABLES: dict[str, Callable[[], str]] = {
    "v1-scripted": lambda: benchmark_table(["realistic-v1", "harsh-v1"]),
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
