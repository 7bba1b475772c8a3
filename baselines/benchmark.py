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
from baselines.evaluation import REFERENCE, _chunks, evaluate
from baselines.metrics import EPISODE_METRICS, strict_json
from baselines.protocol import get_tier

__all__ = [
    "GAP_COLUMNS",
    "TABLE_COLUMNS",
    "format_benchmark_table",
    "gap_to_bound",
    "load_results",
    "pick_fault_seed",
    "run_benchmark",
    "summarise",
    "tier_methods",
]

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


#: Columns added when the table holds a privileged bound (:func:`gap_to_bound`).
GAP_COLUMNS: tuple[tuple[str, str, float, int], ...] = (
    ("violation_gap_to_bound", "violation_gap_to_bound", 1.0, 5),
    ("rmse_ratio_to_bound", "rmse_ratio_to_bound", 1.0, 2),
)

#: Budget of the model-based methods that are neither scripted controllers nor trained agents.
MODEL_BASED = {"mpc": "model-based (nominal plant, datasheet ranges)"}

PRIVILEGED_BUDGET = "privileged: a bound, not a method"


def _budget(name: str) -> str:
    from baselines.policies import PRIVILEGED

    if name in PRIVILEGED:
        return PRIVILEGED_BUDGET
    if name in CONTROLLER_FACTORIES:
        return "scripted"
    if name in MODEL_BASED:
        return MODEL_BASED[name]
    if name in pretrained_names():
        return training_budget(name)
    return "-"


def _is_privileged(name: str, summary: Mapping[str, Any] | None = None) -> bool:
    from baselines.policies import PRIVILEGED

    return name in PRIVILEGED or (summary is not None and summary.get("budget") == PRIVILEGED_BUDGET)


def gap_to_bound(summary: Mapping[str, Mapping[str, Any]]) -> str | None:
    """Add each method's distance to the table's privileged bound to ``summary`` (in place); the bound's name.

    ``violation_gap_to_bound`` = the method's violation fraction minus the bound's (pooled over
    all ticks, as ``violation_fraction``); ``rmse_ratio_to_bound`` = the method's RMS error over
    the bound's. The bound's own row gets 0 and 1. Nothing is added without a privileged row
    (None is returned); more than one privileged row is an error.
    """
    bounds = [n for n, s in summary.items() if _is_privileged(n, s)]
    if not bounds:
        return None
    if len(bounds) > 1:
        raise ValueError(f"a table holds one privileged bound, got {bounds}")
    b = summary[bounds[0]]
    for s in summary.values():
        vf, rm = s.get("violation_fraction"), s.get("rmse_m")
        ok = vf is not None and b.get("violation_fraction") is not None
        s["violation_gap_to_bound"] = float(vf) - float(b["violation_fraction"]) if ok else math.nan  # type: ignore[index]
        ok = rm is not None and b.get("rmse_m") not in (None, 0.0)
        s["rmse_ratio_to_bound"] = float(rm) / float(b["rmse_m"]) if ok else math.nan  # type: ignore[index]
    return bounds[0]


def _cell(v: Any, scale: float, digits: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{float(v) * scale:.{digits}f}"


def format_benchmark_table(summary: Mapping[str, Mapping[str, Any]], tier: str, seeds: Sequence[int]) -> str:
    """Markdown table of the aggregates; headers are the JSON keys (units in brackets)."""
    steps = next(iter(summary.values())).get("max_steps", 20000) if summary else 20000
    bound = next((n for n, s in summary.items() if _is_privileged(n, s)), None)
    columns = TABLE_COLUMNS + (GAP_COLUMNS if bound is not None else ())
    gap = (
        f" `violation_gap_to_bound` = the method's violation fraction minus {bound}'s, `rmse_ratio_to_bound` = "
        f"its RMS error over {bound}'s ({bound} is privileged: it reads the episode's true model, state and "
        "faults; a bound, not a method)."
        if bound is not None
        else ""
    )
    lines = [
        f"Tier `{tier}`, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} episodes of up to {steps} steps); "
        f"aggregates over all episodes (definitions: docs/evaluation.md); `score` = blf-ftc's RMSE / the method's, "
        f"geometric mean over seeds.{gap}",
        "",
        "| method | budget | " + " | ".join(h for _, h, _, _ in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for name, s in summary.items():
        cells = [_cell(s.get(k), sc, d) for k, _, sc, d in columns]
        if name == bound:
            cells[len(TABLE_COLUMNS) :] = ["(bound)"] * len(GAP_COLUMNS)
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


def _read_json(path: Path, what: str) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"no {what} {path}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON ({what}): {exc}") from None
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} is not {what}: not a JSON object")
    return dict(data)


def _result_groups(results: Any) -> list[tuple[str | None, list[Path]]]:
    """``results`` as ``[(label or None, [paths])]``: a path, a list of paths, or ``{label: [paths]}``."""
    if results is None:
        return []
    if isinstance(results, Mapping):
        return [(str(k), [Path(p) for p in ([v] if isinstance(v, (str, Path)) else v)]) for k, v in results.items()]
    if isinstance(results, (str, Path)):
        results = [results]
    return [(None, [Path(p)]) for p in results]


def load_results(results: Any, tier: str, seeds: Sequence[int], max_steps: int) -> dict[str, dict[str, Any]]:
    """Per-seed results computed earlier (``exo-gym evaluate --json`` files), one row per method, checked.

    Files are grouped by their ``policy`` label (or the label given as ``{label: [paths]}``);
    a method's files are joined by seed (e.g. seed ranges run in separate processes). Each file
    must be an evaluation of ``tier`` at ``max_steps`` periods on the tier's env unchanged, and
    each method's files together must hold exactly ``seeds``, each seed once; otherwise
    ``ValueError`` names the file.

    Returns:
        ``{label: {"per_seed" (in the order of seeds), "files", "wall_clock_s", "shield",
        "shield_interventions", "shield_periods", "controller_timing" (per file)}}``.
    """
    t = get_tier(tier)
    want = [int(s) for s in seeds]
    wanted = set(want)
    rows: dict[str, dict[str, Any]] = {}
    for label, paths in _result_groups(results):
        for path in paths:
            data = _read_json(path, "evaluation (exo-gym evaluate --json writes it)")
            if not isinstance(data.get("per_seed"), list):
                raise ValueError(f"{path} is not an evaluation (exo-gym evaluate --json writes it): no 'per_seed' list")
            name = label or data.get("policy")
            if not isinstance(name, str) or not name:
                raise ValueError(f"{path}: no policy label; give one as NAME={path}")
            if data.get("tier") != t.name or data.get("scenario", t.scenario) != t.scenario:
                raise ValueError(f"{path}: an evaluation of tier {data.get('tier')!r}, the benchmark's is {t.name!r}")
            if data.get("max_steps") != int(max_steps):
                raise ValueError(
                    f"{path}: episodes of {data.get('max_steps')} periods, the benchmark's are {max_steps}"
                )
            if data.get("env_kwargs"):
                raise ValueError(f"{path}: run on a changed env ({data['env_kwargs']}), not the tier's")
            missing = [k for k in ("seed", *EPISODE_METRICS) if any(k not in p for p in data["per_seed"])]
            if missing:
                raise ValueError(f"{path}: per-seed results without {missing}")
            got = [int(p["seed"]) for p in data["per_seed"]]
            if "seeds" in data and [int(x) for x in data["seeds"]] != got:
                raise ValueError(f"{path}: its 'seeds' and its per-seed results differ")
            outside = sorted(set(got) - wanted)
            if outside:
                raise ValueError(
                    f"{path}: seeds {outside[:10]}{' ...' if len(outside) > 10 else ''} are not the benchmark's "
                    f"seeds ({want[0]}-{want[-1]}, {len(want)} episodes)"
                )
            row = rows.setdefault(
                name,
                {"per_seed": {}, "files": [], "wall_clock_s": 0.0, "shield": data.get("shield"),
                 "shield_interventions": 0, "shield_periods": 0, "controller_timing": [], "from": {}},
            )  # fmt: skip
            if row["shield"] != data.get("shield"):
                raise ValueError(
                    f"{path}: {name} with shield {data.get('shield')!r}, its other files with {row['shield']!r}"
                )
            for p in data["per_seed"]:
                seed = int(p["seed"])
                if seed in row["per_seed"]:
                    raise ValueError(f"{path}: seed {seed} of {name} is also in {row['from'][seed]}")
                row["per_seed"][seed] = p
                row["from"][seed] = path
            row["files"].append(str(path))
            row["wall_clock_s"] += float(data.get("wall_clock_s") or 0.0)
            if data.get("shield") is not None:
                if "shield_periods" not in data:
                    raise ValueError(f"{path}: a shielded evaluation without its counts (shield_periods); re-run it")
                row["shield_interventions"] += int(data["shield_interventions"])
                row["shield_periods"] += int(data["shield_periods"])
            if data.get("controller_timing"):
                row["controller_timing"].append({"file": str(path), **data["controller_timing"]})
    for name, row in rows.items():
        absent = [x for x in want if x not in row["per_seed"]]
        if absent:
            raise ValueError(
                f"{name} ({', '.join(row['files'])}): no results for {len(absent)} of the benchmark's {len(want)} seeds "
                f"({absent[:10]}{' ...' if len(absent) > 10 else ''})"
            )
        row["per_seed"] = [row["per_seed"][x] for x in want]
        del row["from"]
    return rows


def _base_spec(label: str, shield: str | None) -> str:
    """The policy spec that re-runs a stored method (its label, without ``+shield`` when shielded)."""
    return label[: -len("+shield")] if shield is not None and label.endswith("+shield") else label


def _same_episode(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Two per-seed results equal as written to JSON (NaN as null)."""
    return json.dumps(strict_json(a), sort_keys=True) == json.dumps(strict_json(b), sort_keys=True)


def _stored_rerun(
    label: str, spec: str, shield: str | None, stored: Mapping[str, Any], seed: int, common: Mapping[str, Any],
    source: str, batch: Sequence[int] | None = None,
) -> dict[str, Any] | None:  # fmt: skip
    """The record of ``seed`` for the fault figure, run again; checked against the stored per-seed result.

    The episode is run alone first. ``batch``: the seeds of the vector env the stored row was
    computed in (a row of an earlier ``exo-gym benchmark``): where the episode alone differs, it
    is run again in that batch, which gives a batched policy's numbers (an SB3 agent: torch
    rounds a stacked forward pass differently from a single row's).

    None when ``spec`` names no policy (e.g. an agent given by a path that is gone). A different
    result means the stored results are not this code's: ``ValueError`` names their source.
    """
    from baselines.policies import policy_names

    if spec not in policy_names():
        return None
    kw = {"name": label, "reference": None, "progress": False, "keep_records": [seed], "shield": shield}
    res = evaluate(spec, **{**common, "seeds": [seed]}, **kw)
    got = res["per_seed"][0]
    if not _same_episode(got, stored) and batch is not None and len(batch) > 1:
        res = evaluate(spec, **{**common, "seeds": list(batch)}, **kw)
        got = next(p for p in res["per_seed"] if int(p["seed"]) == seed)
    if not _same_episode(got, stored):
        raise ValueError(
            f"{label}: seed {seed} run again gives another episode than the stored result in {source} "
            f"(rmse_m {got['rmse_m']!r} against {stored['rmse_m']!r}): the stored results are not "
            "this code's; run the method again"
        )
    return res["records"][0]


def run_benchmark(
    methods: Sequence[Any] | None,
    out: str | Path,
    *,
    tier: str = "random",
    seeds: Sequence[int] | None = None,
    max_steps: int | None = None,
    progress: bool = True,
    batch_size: int = 128,
    workers: int = 1,
    log: Callable[[str], None] | None = None,
    shield: str | None = None,
    results: Any = None,
    add_to: str | Path | None = None,
) -> dict[str, Any]:
    """Evaluate ``methods`` on ``tier``, add the stored rows, and write the outputs into ``out``.

    Args:
        methods: policy specs (names, paths, or ``(label, policy)`` pairs for any object
            with ``predict``); None: the tier's table (:func:`tier_methods`), or nothing new with
            ``add_to``.
        out: output directory (created first, so an unwritable path fails at once).
        tier: protocol tier.
        seeds: default: the tier's benchmark seeds (with ``add_to``: they must be its seeds).
        max_steps: default: the protocol's episode length.
        progress: tqdm bars over env-steps.
        batch_size: seeds per vector env.
        workers: processes each method's seeds run in (:func:`baselines.evaluation.evaluate`).
        log: called with one line per finished method (e.g. ``print``).
        shield: a safety filter (:mod:`baselines.shield`, ``"mpc"``): each method that is
            not privileged is also evaluated inside it, as ``"<method>+shield"`` (its
            intervention rate in the summary).
        results: rows computed earlier instead of run here: ``exo-gym evaluate --json`` files
            (a path, a list, or ``{label: [paths]}``), checked by :func:`load_results` against
            the benchmark's tier, seeds and episode length. Their aggregates are computed from
            their per-seed results (the score against this benchmark's blf-ftc); the fault
            figure's episode is run again and must equal the stored one.
        add_to: an earlier ``benchmark.json`` (or its folder) of the same tier, seeds and
            episode length: its rows are kept as they are (not run again but for the fault
            figure's episode, which must reproduce).

    Returns:
        ``{"summary", "table", "payload", "paths"}``; with a privileged row (``oracle``) every
        row also holds its gap to that bound (:func:`gap_to_bound`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = get_tier(tier)
    steps = t.episode_steps if max_steps is None else int(max_steps)
    prior: dict[str, Any] | None = None
    if add_to is not None:
        path = Path(add_to)
        path = path / "benchmark.json" if path.is_dir() else path
        prior = _read_json(path, "benchmark (exo-gym benchmark writes it)")
        if not isinstance(prior.get("summary"), Mapping) or not isinstance(prior.get("per_seed"), Mapping):
            raise ValueError(f"{path} is not a benchmark.json (no summary and per_seed)")
        if prior.get("tier") != t.name:
            raise ValueError(f"{path}: a benchmark of tier {prior.get('tier')!r}, not {t.name!r}")
        if seeds is not None and [int(x) for x in seeds] != [int(x) for x in prior["seeds"]]:
            raise ValueError(f"{path}: a benchmark on other seeds than the ones given")
        seeds = [int(x) for x in prior["seeds"]]
        prior_steps = int(prior.get("protocol", {}).get("max_steps", t.episode_steps))
        if prior_steps != steps:
            raise ValueError(f"{path}: episodes of {prior_steps} periods, not {steps}")
        prior["path"] = str(path)
    seed_list = [int(s) for s in (t.benchmark_seeds if seeds is None else seeds)]
    stored = load_results(results, t.name, seed_list, steps)
    if methods is None:
        methods = [] if prior is not None else tier_methods(t.name)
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
    prior_names = list(prior["summary"]) if prior is not None else []
    names = prior_names + [label for label, _, _ in specs] + list(stored)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"method names must be unique: {dup} given more than once (run, stored or in --add-to)")
    common = {"tier": t.name, "seeds": seed_list, "max_steps": steps, "batch_size": batch_size, "workers": workers}

    t0 = time.perf_counter()
    from exo_gym.vector import ExoKneeEHAVectorEnv

    probe = ExoKneeEHAVectorEnv(num_envs=1, max_episode_steps=steps, scenario=t.scenario)
    dt = float(probe.dt)
    probe.close()
    summary: dict[str, dict[str, Any]] = {}
    per_seed: dict[str, list] = {}
    fault_records: dict[str, dict[str, Any]] = {}
    # the reference first: its episodes give the score's denominator and the fault shown
    reference: dict[str, Any] | None = None
    if prior is not None and REFERENCE in prior["per_seed"]:
        ref_per = list(prior["per_seed"][REFERENCE])
        pick = pick_fault_seed(ref_per, dt)
    else:
        reference = evaluate(REFERENCE, **common, reference=None, progress=progress, keep_records=True)
        ref_per = reference["per_seed"]
        pick = pick_fault_seed(ref_per, dt)
        ref_records = reference.pop("records")
        if pick is not None:
            reference["records"] = [
                {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in r.items()}
                for r in ref_records
                if r["seed"] == pick[0]
            ]
    keep = [] if pick is None else [pick[0]]
    # the seeds of the vector env a benchmark run computed the fault figure's episode in
    pick_batch = None if pick is None else next(c for c in _chunks(seed_list, batch_size) if pick[0] in c)
    if prior is not None:
        for label in prior_names:
            summary[label] = dict(prior["summary"][label])
            per_seed[label] = list(prior["per_seed"][label])
            if pick is not None:
                base = _base_spec(label, summary[label].get("shield"))
                row = next(p for p in per_seed[label] if int(p["seed"]) == pick[0])
                # a row the earlier benchmark ran itself (not one it stored) came from its batch
                batch = None if "stored_results" in summary[label] else pick_batch
                rec = _stored_rerun(
                    label, base, summary[label].get("shield"), row, pick[0], common, prior["path"], batch=batch
                )
                if rec is not None:
                    fault_records[label] = rec
                elif log is not None:
                    log(f"{label}: not in the fault figure ({base!r} names no policy to run its episode again)")
    for label, spec, shield_name in specs:
        if label == REFERENCE and spec == REFERENCE and shield_name is None and reference is not None:
            res = dict(reference)
            res.update(score=1.0, reference=REFERENCE)
        else:
            res = evaluate(
                spec,
                **common,
                name=label,
                reference=ref_per,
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
    for label, row in stored.items():
        from baselines.metrics import aggregate

        res = {
            "policy": label,
            "controller": label,
            "tier": t.name,
            "scenario": t.scenario,
            "max_steps": steps,
            "protocol": t.is_protocol(seed_list, steps),
            "reference": REFERENCE,
            "wall_clock_s": row["wall_clock_s"],
            **aggregate(row["per_seed"], ref_per),
            "per_seed": row["per_seed"],
        }
        s = summarise(res)
        s["stored_results"] = row["files"]
        if row["controller_timing"]:
            s["controller_timing"] = row["controller_timing"]
        base = _base_spec(label, row["shield"])
        s["budget"] = _budget(label)
        if row["shield"] is not None:
            rate = row["shield_interventions"] / row["shield_periods"] if row["shield_periods"] else math.nan
            s.update(shield=row["shield"], shield_intervention_rate=rate,
                     shield_interventions=row["shield_interventions"], shield_periods=row["shield_periods"])  # fmt: skip
            s["budget"] = f"{_budget(base)} + shield ({rate:.1%} of periods filtered)"
        summary[label] = s
        per_seed[label] = row["per_seed"]
        if pick is not None:
            p = next(p for p in row["per_seed"] if int(p["seed"]) == pick[0])
            rec = _stored_rerun(label, base, row["shield"], p, pick[0], common, ", ".join(row["files"]))
            if rec is not None:
                fault_records[label] = rec
            elif log is not None:
                log(f"{label}: not in the fault figure ({base!r} names no policy to run its episode again)")
        if log is not None:
            log(f"{label}: stored ({', '.join(row['files'])}), rmse_m {res['rmse_m']:.4g}, score {res['score']:.3g}")
    # the bound last
    order = [n for n in summary if not _is_privileged(n, summary[n])] + [
        n for n in summary if _is_privileged(n, summary[n])
    ]
    summary = {n: summary[n] for n in order}
    per_seed = {n: per_seed[n] for n in order}
    fault_records = {n: fault_records[n] for n in order if n in fault_records}
    gap_to_bound(summary)
    wall = time.perf_counter() - t0
    names = list(summary)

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

    shown = {n: f"{n} (privileged bound)" if _is_privileged(n, summary[n]) else n for n in names}
    paths["bars"] = benchmark_bars(
        {shown[n]: s for n, s in summary.items()},
        {shown[n]: p for n, p in per_seed.items()},
        out / "benchmark_bars.png",
        title=f"tier {t.name}",
    )
    if pick is not None and fault_records:
        paths["fault"] = fault_small_multiples(
            {shown[n]: r for n, r in fault_records.items()},
            pick[1],
            out / "benchmark_fault.png",
            title=f"tier {t.name}, seed {pick[0]}",
        )
    return {"summary": summary, "table": table, "payload": payload, "paths": paths}
