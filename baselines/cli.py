"""The ``exo-gym`` command line: ``paper``, ``evaluate``, ``benchmark`` and ``--list``.

``exo-gym paper [--out DIR]`` runs the paper scenario with every controller, writes the
figures matching the paper's Figs. 3-8 and ``metrics.json``, and prints the per-window
table. ``exo-gym evaluate --controller NAME --scenario paper|random --seeds A-B [--json]``
runs one episode per seed and prints aggregate metrics.

Policies are looked up in :data:`POLICIES` (name -> factory(env) returning an object with
``predict`` and ``reset``); other packages (e.g. pretrained agents) extend it with
:func:`register_policy`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import CONTROLLER_FACTORIES
from baselines.runner import PAPER_WINDOWS, episode_metrics, run_episode, window_metrics

__all__ = ["POLICIES", "main", "paper_metrics", "parse_seeds", "register_policy"]

#: Name -> factory(env) of every policy the CLI can run; the scripted controllers first.
POLICIES: dict[str, Callable[[Any], Any]] = {name: factory for name, factory in CONTROLLER_FACTORIES.items()}

SCENARIO_CHOICES: tuple[str, ...] = ("paper", "random")
AGGREGATE_KEYS: tuple[str, ...] = ("rmse_m", "max_abs_error_m", "violation_fraction", "terminated_fraction", "u_rms")


def register_policy(name: str, factory: Callable[[Any], Any]) -> None:
    """Add a policy to the CLI's registry (``--list``, ``evaluate --controller``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if name in POLICIES:
        raise ValueError(f"a policy named {name!r} is already registered")
    POLICIES[name] = factory


def parse_seeds(text: str) -> list[int]:
    """Parse ``"A-B"`` (inclusive) or ``"A"`` into a list of non-negative seeds.

    Raises:
        ValueError: with the accepted forms, for anything else.
    """
    form = "expected 'A-B' (inclusive range, A <= B) or a single 'A', with non-negative integers, e.g. '0-49'"
    parts = text.strip().split("-")
    try:
        if len(parts) == 1:
            lo = hi = int(parts[0])
        elif len(parts) == 2:
            lo, hi = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise ValueError(f"malformed --seeds {text!r}: {form}") from None
    if lo < 0 or hi < lo:
        raise ValueError(f"malformed --seeds {text!r}: {form}")
    return list(range(lo, hi + 1))


def _make_env(scenario: str, max_steps: int | None) -> Any:
    import gymnasium as gym

    import exo_gym  # noqa: F401  (registers the env)

    kwargs = {} if max_steps is None else {"max_episode_steps": max_steps}
    return gym.make("exo_gym/ExoKneeEHA-v0", scenario=scenario, **kwargs)


def _register_pretrained() -> None:
    """Add the pretrained agents found in ``train/pretrained`` to :data:`POLICIES`."""
    try:
        from train.agents import available_pretrained
    except ImportError:  # pragma: no cover - train ships with the package
        return
    for name, factory in available_pretrained().items():
        POLICIES.setdefault(name, factory)


def _policy(name: str, env: Any) -> Any:
    if name not in POLICIES:
        raise ValueError(f"unknown controller {name!r}; valid choices are: {', '.join(POLICIES)}")
    return POLICIES[name](env)


def paper_metrics(record: dict[str, Any]) -> dict[str, Any]:
    """Per-window metrics of a paper-scenario record (the windows of :data:`PAPER_WINDOWS`)."""
    return {
        "terminated": record["terminated"],
        "n_steps": record["n_steps"],
        "t_end_s": float(record["t"][-1]),
        "episode": episode_metrics(record),
        "windows": {label: window_metrics(record, *w) for label, *w in PAPER_WINDOWS},
    }


def _fmt(v: float, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * scale:.{digits}f}"


def format_paper_table(metrics: dict[str, dict[str, Any]], k_c_m: float) -> str:
    """Markdown table of the per-window paper metrics (errors in mm)."""
    lines = [
        f"k_c = {k_c_m * 1e3:.2f} mm",
        "",
        "| controller | window | max abs e [mm] | RMS e [mm] | steps abs e >= k_c | RMS u | terminated |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        for label, w in m["windows"].items():
            lines.append(
                f"| {name} | {label} | {_fmt(w['max_abs_error_m'], 1e3)} | {_fmt(w['rmse_m'], 1e3, 4)} | "
                f"{w['violations']} | {_fmt(w['u_rms'], 1.0, 1)} | {'yes' if w['terminated'] else 'no'} |"
            )
    return "\n".join(lines)


def cmd_paper(args: argparse.Namespace) -> int:
    """Run every controller on the paper scenario; write figures and metrics.json."""
    from baselines.figures import write_figures

    env = _make_env("paper", args.max_steps)
    names = args.controllers or list(CONTROLLER_FACTORIES)
    for name in names:
        if name not in POLICIES:
            raise ValueError(f"unknown controller {name!r}; valid choices are: {', '.join(POLICIES)}")
    records = {}
    for name in names:
        policy = _policy(name, env)
        records[name] = run_episode(policy, env, seed=args.seed, progress=not args.quiet, desc=name)
    metrics = {name: paper_metrics(rec) for name, rec in records.items()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    k_c = float(env.unwrapped.k_c)
    payload = {
        "scenario": "paper",
        "seed": args.seed,
        "k_c_m": k_c,
        "control_period_s": float(env.unwrapped.dt),
        "n_steps_max": int(env.spec.max_episode_steps),
        "windows": [w[0] for w in PAPER_WINDOWS],
        "controllers": metrics,
    }
    (out / "metrics.json").write_text(json.dumps(payload, indent=2))
    written = write_figures(records, out, env.unwrapped.config.geometry)
    env.close()
    print(format_paper_table(metrics, k_c))
    print(f"\nwrote {out / 'metrics.json'} and {len(written)} figures in {out}")
    return 0


def evaluate(
    name: str, scenario: str, seeds: Sequence[int], *, max_steps: int | None = None, progress: bool = False
) -> dict[str, Any]:
    """One episode per seed; aggregate and per-seed metrics (the ``evaluate`` command's data).

    Aggregates: ``rmse_m`` (RMS of e over all steps of all episodes), ``max_abs_error_m``,
    ``violation_fraction`` (steps with |e| >= k_c over all steps), ``terminated_fraction``
    (episodes ended early by termination), ``u_rms`` (applied input over all steps).
    """
    env = _make_env(scenario, max_steps)
    policy = _policy(name, env)
    per_seed = []
    sq_e = sq_u = 0.0
    n_total = n_viol = 0
    it: Any = seeds
    if progress:
        from tqdm import tqdm

        it = tqdm(seeds, desc=f"{name} {scenario}", unit="episode")
    for seed in it:
        rec = run_episode(policy, env, seed=int(seed))
        m = episode_metrics(rec)
        e = rec["error"][1:]
        u = rec["u"][1:]
        sq_e += float(np.sum(e * e))
        sq_u += float(np.sum(u * u))
        n_total += e.size
        n_viol += int(np.sum(np.abs(e) >= rec["k_c"]))
        per_seed.append({"seed": int(seed), **m})
    env.close()
    return {
        "controller": name,
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "rmse_m": math.sqrt(sq_e / n_total),
        "max_abs_error_m": max(p["max_abs_error_m"] for p in per_seed),
        "violation_fraction": n_viol / n_total,
        "terminated_fraction": sum(p["terminated"] for p in per_seed) / len(per_seed),
        "u_rms": math.sqrt(sq_u / n_total),
        "n_steps": n_total,
        "per_seed": per_seed,
    }


def cmd_evaluate(args: argparse.Namespace) -> int:
    """The ``evaluate`` command."""
    seeds = parse_seeds(args.seeds)
    if args.controller not in POLICIES:
        raise ValueError(f"unknown controller {args.controller!r}; valid choices are: {', '.join(POLICIES)}")
    show = not args.quiet and len(seeds) > 1
    res = evaluate(args.controller, args.scenario, seeds, max_steps=args.max_steps, progress=show)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"controller {res['controller']}, scenario {res['scenario']}, seeds {args.seeds} ({len(seeds)} episodes)")
        for key in AGGREGATE_KEYS:
            print(f"  {key:20s} {res[key]:.6g}")
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    """The ``benchmark`` command."""
    from baselines.benchmark import run_benchmark

    seeds = parse_seeds(args.seeds)
    names = args.controllers or list(POLICIES)
    for name in names:
        if name not in POLICIES:
            raise ValueError(f"unknown controller {name!r}; valid choices are: {', '.join(POLICIES)}")
    res = run_benchmark(names, seeds, Path(args.out), progress=not args.quiet)
    print(res["table"])
    print(f"\nwrote benchmark.md, benchmark.json and figures in {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``exo-gym``."""
    parser = argparse.ArgumentParser(
        prog="exo-gym", description="exo-gym: EHA exoskeleton knee benchmark and baselines"
    )
    parser.add_argument("--list", action="store_true", help="list the available controllers and exit")
    sub = parser.add_subparsers(dest="command")
    p = sub.add_parser("paper", help="run the paper scenario with every controller; write figures and metrics.json")
    p.add_argument("--out", default="out/paper", help="output directory (default: out/paper)")
    p.add_argument("--seed", type=int, default=0, help="reset seed (draws the rand(1) leakage terms; default 0)")
    p.add_argument(
        "--max-steps", type=int, default=None, help="episode length in control periods (default: 20000 = 10 s)"
    )
    p.add_argument("--controllers", nargs="+", default=None, help="subset of controllers to run (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_paper)
    e = sub.add_parser("evaluate", help="one episode per seed; aggregate metrics")
    e.add_argument("--controller", required=True, help="controller name (see --list)")
    e.add_argument("--scenario", default="random", help="paper or random (default: random)")
    e.add_argument("--seeds", default="0", help="'A-B' (inclusive) or 'A' (default: 0)")
    e.add_argument("--max-steps", type=int, default=None, help="episode length in control periods (default: 20000)")
    e.add_argument("--json", action="store_true", help="print one JSON object (aggregates and a per-seed list)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_evaluate)
    b = sub.add_parser("benchmark", help="every controller and pretrained agent on held-out random scenarios")
    b.add_argument("--seeds", default="1000-1099", help="'A-B' (inclusive; default 1000-1099, never used in training)")
    b.add_argument("--out", default="out/benchmark", help="output directory (default: out/benchmark)")
    b.add_argument("--controllers", nargs="+", default=None, help="subset of methods (default: all, see --list)")
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    b.set_defaults(func=cmd_benchmark, max_steps=None)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``exo-gym`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _register_pretrained()
    if args.list:
        for name in POLICIES:
            print(name)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "scenario", "paper") not in SCENARIO_CHOICES:
        choices = ", ".join(SCENARIO_CHOICES)
        parser.error(f"argument --scenario: invalid choice {args.scenario!r} (choose from {choices})")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"argument --max-steps: must be a positive integer, got {args.max_steps}")
    try:
        return int(args.func(args))
    except ValueError as exc:
        parser.error(str(exc))
    return 1  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
