"""``exo-gym benchmark``: every method on the same held-out seeds of one tier.

:func:`run_benchmark` evaluates each method with :func:`baselines.evaluation.evaluate`
(batched), scores it against blf-ftc on the same seeds, and writes into ``out``:

* ``benchmark.json``: the protocol, per method the aggregates of
  :func:`baselines.metrics.aggregate` plus ``<metric>_mean`` / ``<metric>_std`` across
  episodes of each per-episode metric, the per-seed metrics, budgets and wall-clock times
  (strict JSON: ``null``, never ``NaN``);
* ``benchmark.md``: the table (:func:`format_benchmark_table`), column names = JSON keys;
* ``benchmark_bars.png`` (main metrics with 95 % bootstrap intervals) and
  ``benchmark_fault.png`` (the error around one fault onset, one panel per method).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.agents import pretrained_names, pretrained_tier, training_budget
from baselines.controllers import CONTROLLER_FACTORIES
from baselines.evaluation import REFERENCE, evaluate
from baselines.metrics import EPISODE_METRICS, strict_json
from baselines.protocol import get_tier

__all__ = ["TABLE_COLUMNS", "format_benchmark_table", "pick_fault_seed", "run_benchmark", "summarise", "tier_methods"]

#: Per-episode metrics summarised as ``_mean`` / ``_std`` across episodes.
PER_EPISODE_SUMMARY: tuple[str, ...] = tuple(k for k in EPISODE_METRICS if k not in ("n_faults", "n_unrecovered"))

#: Markdown columns: (JSON key in the summary, header, scale, digits).
TABLE_COLUMNS: tuple[tuple[str, str, float, int], ...] = (
    ("rmse_m", "rmse_m [mm]", 1e3, 4),
    ("rmse_cvar10_m", "rmse_cvar10_m [mm]", 1e3, 4),
    ("max_abs_error_m", "max_abs_error_m [mm]", 1e3, 3),
    ("violation_fraction", "violation_fraction", 1.0, 5),
    ("success_rate", "success_rate", 1.0, 2),
    ("terminated_fraction", "terminated_fraction", 1.0, 2),
    ("u_rms", "u_rms", 1.0, 1),
    ("u_cmd_tv", "u_cmd_tv", 1.0, 0),
    ("fault_max_abs_error_m", "fault_max_abs_error_m [mm]", 1e3, 3),
    ("recovery_time_s", "recovery_time_s [ms]", 1e3, 1),
    ("recovered_fraction", "recovered_fraction", 1.0, 2),
    ("score", "score", 1.0, 3),
)


def tier_methods(tier: str) -> list[str]:
    """The methods of a tier's table: every scripted controller, then that tier's shipped agents.

    The agents' tier is :func:`baselines.agents.pretrained_tier`; the agents of the
    ``random`` tier also stand in the ``paper`` tier's table, as before the tiers existed.
    """
    home = {"paper": "random"}.get(tier, tier)
    return [*CONTROLLER_FACTORIES, *(n for n in pretrained_names() if pretrained_tier(n) == home)]


def summarise(result: Mapping[str, Any]) -> dict[str, Any]:
    """The aggregates of one evaluation plus mean/std across episodes of each per-episode metric."""
    out = {k: v for k, v in result.items() if k not in ("per_seed", "records", "seeds")}
    per = result["per_seed"]
    for key in PER_EPISODE_SUMMARY:
        vals = np.array([math.nan if p[key] is None else float(p[key]) for p in per])
        vals = vals[np.isfinite(vals)]
        out[f"{key}_mean"] = float(vals.mean()) if vals.size else math.nan
        out[f"{key}_std"] = float(vals.std(ddof=1)) if vals.size > 1 else (0.0 if vals.size else math.nan)
    return out


def _budget(name: str) -> str:
    from baselines.policies import PRIVILEGED

    if name in PRIVILEGED:
        return "privileged: a bound, not a method"
    if name in CONTROLLER_FACTORIES:
        return "scripted"
    if name in pretrained_names():
        return training_budget(name)
    return "-"


def _cell(v: Any, scale: float, digits: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{float(v) * scale:.{digits}f}"


def format_benchmark_table(summary: Mapping[str, Mapping[str, Any]], tier: str, seeds: Sequence[int]) -> str:
    """Markdown table of the aggregates; headers are the JSON keys (units in brackets)."""
    steps = next(iter(summary.values())).get("max_steps", 20000) if summary else 20000
    lines = [
        f"Tier `{tier}`, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} episodes of up to {steps} steps); "
        f"aggregates over all episodes (definitions: docs/evaluation.md); `score` = blf-ftc's RMSE / the method's, "
        f"geometric mean over seeds.",
        "",
        "| method | budget | " + " | ".join(h for _, h, _, _ in TABLE_COLUMNS) + " |",
        "|---|---|" + "---|" * len(TABLE_COLUMNS),
    ]
    for name, s in summary.items():
        cells = [_cell(s.get(k), sc, d) for k, _, sc, d in TABLE_COLUMNS]
        lines.append(f"| {name} | {s.get('budget', _budget(name))} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pick_fault_seed(
    per_seed: Sequence[Mapping[str, Any]], dt: float = 5e-4, before_s: float = 0.2, after_s: float = 0.8
) -> tuple[int, float] | None:
    """``(seed, onset_s)``: the first episode with a fault onset that leaves room for the window."""
    for p in per_seed:
        for f in p.get("faults", ()):
            if f["onset_s"] >= before_s and f["onset_s"] + after_s <= p["n_steps"] * dt + 1e-9:
                return int(p["seed"]), float(f["onset_s"])
    for p in per_seed:
        if p.get("faults"):
            return int(p["seed"]), float(p["faults"][0]["onset_s"])
    return None


def run_benchmark(
    methods: Sequence[Any] | None,
    out: str | Path,
    *,
    tier: str = "random",
    seeds: Sequence[int] | None = None,
    max_steps: int | None = None,
    progress: bool = True,
    batch_size: int = 128,
    log: Callable[[str], None] | None = None,
    shield: str | None = None,
) -> dict[str, Any]:
    """Evaluate ``methods`` on ``tier`` and write the outputs into ``out``.

    Args:
        methods: policy specs (names, paths, or ``(label, policy)`` pairs for any object
            with ``predict``); None: the tier's table (:func:`tier_methods`).
        out: output directory (created first, so an unwritable path fails at once).
        tier: protocol tier.
        seeds: default: the tier's benchmark seeds.
        max_steps: default: the protocol's episode length.
        progress: tqdm bars over env-steps.
        batch_size: seeds per vector env.
        log: called with one line per finished method (e.g. ``print``).
        shield: a safety filter (:mod:`baselines.shield`, ``"mpc"``): each method that is
            not privileged is also evaluated inside it, as ``"<method>+shield"`` (its
            intervention rate in the summary).

    Returns:
        ``{"summary", "table", "payload", "paths"}``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = get_tier(tier)
    seed_list = [int(s) for s in (t.benchmark_seeds if seeds is None else seeds)]
    steps = t.episode_steps if max_steps is None else int(max_steps)
    if methods is None:
        methods = tier_methods(t.name)
    specs = [(m, m, None) if isinstance(m, str) else (*m, None) for m in methods]
    if shield is not None:
        from baselines.policies import PRIVILEGED
        from baselines.shield import SHIELDS

        if shield not in SHIELDS:
            raise ValueError(f"unknown shield {shield!r}; valid choices are {sorted(SHIELDS)}")
        shielded = [
            (f"{label}+shield", spec, shield)
            for label, spec, _ in specs
            if not (isinstance(spec, str) and spec in PRIVILEGED) and not getattr(spec, "privileged", False)
        ]
        specs = specs + shielded
    names = [label for label, _, _ in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"method names must be unique, got {names}")
    common = {"tier": t.name, "seeds": seed_list, "max_steps": steps, "batch_size": batch_size}

    t0 = time.perf_counter()
    from exo_gym.vector import ExoKneeEHAVectorEnv

    probe = ExoKneeEHAVectorEnv(num_envs=1, max_episode_steps=steps, scenario=t.scenario)
    dt = float(probe.dt)
    probe.close()
    # the reference first: its episodes give the score's denominator and the fault shown
    reference = evaluate(REFERENCE, **common, reference=None, progress=progress, keep_records=True)
    pick = pick_fault_seed(reference["per_seed"], dt)
    ref_records = reference.pop("records")
    if pick is not None:
        ref_records = [
            {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in r.items()}
            for r in ref_records
            if r["seed"] == pick[0]
        ]
        reference["records"] = ref_records
    keep = [] if pick is None else [pick[0]]
    summary: dict[str, dict[str, Any]] = {}
    per_seed: dict[str, list] = {}
    fault_records: dict[str, dict[str, Any]] = {}
    for label, spec, shield_name in specs:
        if label == REFERENCE and spec == REFERENCE and shield_name is None:
            res = dict(reference)
            res.update(score=1.0, reference=REFERENCE)
        else:
            res = evaluate(
                spec,
                **common,
                name=label,
                reference=reference["per_seed"],
                progress=progress,
                keep_records=keep,
                shield=shield_name,
            )
            res["reference"] = REFERENCE
        if pick is not None:
            fault_records[label] = next(r for r in res["records"] if r["seed"] == pick[0])
        s = summarise(res)
        s["budget"] = _budget(label)
        if shield_name is not None:  # the wrapped method's budget, filtered
            base = _budget(spec if isinstance(spec, str) else label[: -len("+shield")])
            s["budget"] = f"{base} + shield ({res['shield_intervention_rate']:.1%} of periods filtered)"
        summary[label] = s
        per_seed[label] = res["per_seed"]
        if log is not None:
            log(f"{label}: {res['wall_clock_s']:.1f} s, rmse_m {res['rmse_m']:.4g}, score {res['score']:.3g}")
    wall = time.perf_counter() - t0

    payload = {
        "protocol": {**t.as_dict(), "seeds_used": f"{seed_list[0]}-{seed_list[-1]}", "max_steps": steps},
        "protocol_followed": t.is_protocol(seed_list, steps),
        "tier": t.name,
        "scenario": t.scenario,
        "seeds": seed_list,
        "reference": REFERENCE,
        "summary": summary,
        "per_seed": per_seed,
        "budgets": {n: summary[n]["budget"] for n in names},
        "wall_clock_s": {"total": wall, **{n: summary[n]["wall_clock_s"] for n in names}},
        "fault_figure": None if pick is None else {"seed": pick[0], "onset_s": pick[1]},
    }
    paths = {"json": out / "benchmark.json", "table": out / "benchmark.md"}
    paths["json"].write_text(json.dumps(strict_json(payload), indent=1, allow_nan=False) + "\n")
    table = format_benchmark_table(summary, t.name, seed_list)
    paths["table"].write_text(table + "\n")

    from baselines.figures import benchmark_bars, fault_small_multiples

    paths["bars"] = benchmark_bars(summary, per_seed, out / "benchmark_bars.png", title=f"tier {t.name}")
    if pick is not None:
        paths["fault"] = fault_small_multiples(
            fault_records, pick[1], out / "benchmark_fault.png", title=f"tier {t.name}, seed {pick[0]}"
        )
    return {"summary": summary, "table": table, "payload": payload, "paths": paths}
