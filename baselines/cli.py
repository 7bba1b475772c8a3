"""The ``exo-gym`` command line: argument parsing and printing only.

``exo-gym paper`` runs the paper scenario with every controller (Figs. 3-8,
``metrics.json``); ``exo-gym evaluate`` evaluates one policy on a seed range
(:func:`baselines.evaluation.evaluate`); ``exo-gym benchmark --tier T`` runs every method
on the tier's benchmark seeds (:func:`baselines.benchmark.run_benchmark`); ``--list``
prints the policy names. Any error (bad arguments, unreadable or unwritable paths,
gymnasium errors) ends with one line on stderr and exit status 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from baselines.metrics import AGGREGATE_METRICS, strict_json
from baselines.policies import POLICIES, policy_names, register_policy
from baselines.runner import paper_metrics

__all__ = ["POLICIES", "build_parser", "main", "paper_metrics", "parse_seeds", "register_policy"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``exo-gym: error: ...``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print one line and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see {self.prog} --help)\n")


#: The most episodes one command runs (a typo such as 0-999999999 fails at once, not out of memory).
MAX_SEEDS = 100_000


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
    if hi - lo + 1 > MAX_SEEDS:
        raise ValueError(f"--seeds {text!r} asks for {hi - lo + 1} episodes; at most {MAX_SEEDS} per run")
    return list(range(lo, hi + 1))


def _check_names(names: Sequence[str]) -> None:
    valid = policy_names()
    for name in names:
        if name not in valid:
            raise ValueError(f"unknown controller {name!r}; valid choices are: {', '.join(valid)}")


def _residual_options(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "residual_base": args.residual_base,
        "scale": args.scale,
        "decision_period": args.decision_period,
        "algo": args.algo,
    }


def cmd_paper(args: argparse.Namespace) -> int:
    """Run every controller on the paper scenario; write figures and metrics.json."""
    import gymnasium as gym

    import exo_gym
    from baselines.controllers import CONTROLLER_FACTORIES, make_controller
    from baselines.figures import write_figures
    from baselines.runner import PAPER_WINDOWS, format_paper_table, run_episode

    scenario = "paper" if args.tier == "ideal" else f"paper-{args.tier}"
    # blf-chain is blf-ftc on the ideal plant: the reproduction shows the paper's four
    names = args.controllers or [n for n in CONTROLLER_FACTORIES if args.tier != "ideal" or n != "blf-chain"]
    for name in names:
        if name not in CONTROLLER_FACTORIES:
            raise ValueError(f"unknown controller {name!r}; valid choices are: {', '.join(CONTROLLER_FACTORIES)}")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps must be a positive integer, got {args.max_steps}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kwargs = {} if args.max_steps is None else {"max_episode_steps": args.max_steps}
    env = gym.make(exo_gym.ENV_ID, scenario=scenario, **kwargs)
    try:
        records = {
            name: run_episode(make_controller(name, env), env, seed=args.seed, progress=not args.quiet, desc=name)
            for name in names
        }
        metrics = {name: paper_metrics(rec) for name, rec in records.items()}
        k_c = float(env.unwrapped.k_c)
        n_max = int(env.spec.max_episode_steps)
        payload = {
            "scenario": scenario,
            "seed": args.seed,
            "k_c_m": k_c,
            "control_period_s": float(env.unwrapped.dt),
            "n_steps_max": n_max,
            "windows": [w[0] for w in PAPER_WINDOWS],
            "controllers": metrics,
        }
        (out / "metrics.json").write_text(json.dumps(strict_json(payload), indent=2, allow_nan=False))
        ftc = "blf-chain" if args.tier != "ideal" and "blf-chain" in records else "blf-ftc"
        written = write_figures(
            records, out, env.unwrapped.config.geometry, t_end_s=n_max * float(env.unwrapped.dt), ftc=ftc
        )
    finally:
        env.close()
    print(format_paper_table(metrics, k_c))
    print(f"\nwrote {out / 'metrics.json'} and {len(written)} figures in {out}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """The ``evaluate`` command."""
    from baselines.evaluation import evaluate
    from baselines.protocol import get_tier

    seeds = parse_seeds(args.seeds) if args.seeds is not None else list(get_tier(args.tier).benchmark_seeds)
    seeds_text = args.seeds if args.seeds is not None else f"{seeds[0]}-{seeds[-1]} (the tier's benchmark seeds)"
    if (args.controller is None) == (args.agent is None):
        raise ValueError("give exactly one of --controller NAME and --agent PATH")
    if args.controller is not None:
        _check_names([args.controller])
        if args.algo is not None:
            raise ValueError("--algo applies to --agent PATH, not to --controller")
    spec = args.controller if args.controller is not None else args.agent
    reference = None if args.reference == "none" else args.reference
    res = evaluate(
        spec,
        args.tier,
        seeds,
        max_steps=args.max_steps,
        reference=reference,
        progress=not args.quiet,
        batch_size=args.batch_size,
        shield=args.shield,
        workers=args.workers,
        **_residual_options(args),
    )
    if args.json:
        print(json.dumps(strict_json(res), allow_nan=False))
    else:
        print(f"policy {res['policy']}, tier {res['tier']}, seeds {seeds_text} ({len(seeds)} episodes)")
        for key in AGGREGATE_METRICS:
            v = res[key]
            missing = v is None or (isinstance(v, float) and math.isnan(v))  # e.g. score with --reference none
            print(f"  {key:22s} {'-' if missing else format(v, '.6g')}")
        if args.shield is not None:
            print(f"  {'shield_intervention_rate':22s} {res['shield_intervention_rate']:.4g}")
        print(f"  {'wall_clock_s':22s} {res['wall_clock_s']:.3g}")
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    """The ``benchmark`` command."""
    from baselines.agents import load_agent
    from baselines.benchmark import run_benchmark
    from baselines.protocol import get_tier

    tier = get_tier(args.tier)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    from baselines.benchmark import tier_methods

    # default: the tier's table, the scripted controllers and the agents trained on that tier
    # (with --add-to: only what is given)
    default = [] if args.add_to is not None else tier_methods(tier.name)
    names = args.controllers if args.controllers is not None else default
    _check_names(names)
    if not args.agent and any(v is not None for v in _residual_options(args).values()):
        raise ValueError("--residual-base/--scale/--decision-period/--algo need --agent PATH")
    if args.add_to is not None and args.out is None:
        add = Path(args.add_to)
        out = add if add.is_dir() else add.parent  # the table is rewritten where it is
    else:
        out = Path(args.out if args.out is not None else f"out/benchmark/{tier.name}")
    methods: list[Any] = list(names)
    if args.agent:
        from exo_gym.vector import ExoKneeEHAVectorEnv

        env = ExoKneeEHAVectorEnv(num_envs=1, scenario=tier.scenario)
        for path in args.agent:
            pol = load_agent(path, env, **_residual_options(args))
            label = getattr(pol, "name", None) or Path(path).stem
            if label in names or any(label == m[0] for m in methods if isinstance(m, tuple)):
                label = str(path)  # two runs with the same folder or file name: tell them apart by path
            methods.append((label, pol))
        env.close()
    out.mkdir(parents=True, exist_ok=True)
    res = run_benchmark(
        methods,
        out,
        tier=tier.name,
        seeds=seeds,
        max_steps=args.max_steps,
        progress=not args.quiet,
        batch_size=args.batch_size,
        workers=args.workers,
        log=None if args.quiet else (lambda line: print(line, file=sys.stderr)),
        shield=args.shield,
        results=_results_option(args.results),
        add_to=args.add_to,
    )
    print(res["table"])
    print(f"\nwrote {', '.join(p.name for p in res['paths'].values())} in {out}")
    return 0


def _results_option(specs: Sequence[str] | None) -> dict[str, list[str]] | list[str] | None:
    """``--results``: ``FILE`` (labelled by its policy) or ``NAME=FILE[,FILE...]``; a mapping when any is named."""
    if not specs:
        return None
    named: dict[str, list[str]] = {}
    plain: list[str] = []
    for spec in specs:
        name, sep, files = spec.partition("=")
        if sep and name and files and not Path(spec).is_file():
            named.setdefault(name, []).extend(files.split(","))
        else:
            plain.extend(spec.split(","))
    if not named:
        return plain
    if plain:
        raise ValueError("--results: give every file as NAME=FILE[,FILE...] or none (mixed: " + ", ".join(plain) + ")")
    return named


def cmd_compare(args: argparse.Namespace) -> int:
    """The ``compare`` command: methods of a benchmark against a base, paired by seed."""
    from baselines import aggregate
    from baselines.paired import compare_methods, format_comparison, load_benchmark

    path = Path(args.benchmark)
    if (path / "aggregate.json").is_file() or path.name == "aggregate.json":
        result = aggregate.load(path)
        names = [args.base, *(args.methods or [n for n in result["methods"] if n != args.base])]
        unknown = [n for n in names if n not in result["methods"]]
        if unknown:
            raise ValueError(f"not in {path}: {unknown}; it holds {list(result['methods'])}")
        result = {**result, "methods": {n: result["methods"][n] for n in names}}
        summary = aggregate.summarise(result, args.base)
        print(json.dumps(strict_json(summary), allow_nan=False) if args.json else aggregate.format_table(summary))
        return 0
    bench = load_benchmark(args.benchmark)
    rows = compare_methods(bench, args.base, args.methods)
    names = [args.base, *(r["method"] for r in rows)]
    result = aggregate.from_benchmark(bench)
    summary = aggregate.summarise({**result, "methods": {n: result["methods"][n] for n in names}}, args.base)
    if args.json:
        print(json.dumps(strict_json({"paired": rows, "aggregate": summary}), allow_nan=False))
    else:
        print(format_comparison(rows))
        print()
        print(aggregate.format_table(summary))
    return 0


def cmd_aggregate(args: argparse.Namespace) -> int:
    """The ``aggregate`` command: learned methods over their training seeds, with rliable's statistics."""
    from baselines import aggregate

    methods: dict[str, list[Path]] = {}
    for spec in args.method or []:
        name, sep, patterns = spec.partition("=")
        if not sep or not name or not patterns:
            raise ValueError(f"--method {spec!r}: expected NAME=RUN_FOLDERS (a glob, or paths joined by ',')")
        methods[name] = aggregate.collect(patterns.split(","))
    files: dict[str, list[str]] = {}
    for spec in args.evaluation or []:
        name, sep, paths = spec.partition("=")
        if not sep or not name or not paths:
            raise ValueError(
                f"--evaluation {spec!r}: expected NAME=FILE (exo-gym evaluate --json output; files joined by ',')"
            )
        files[name] = paths.split(",")
    if not methods and not args.controllers and not files:
        raise ValueError("nothing to aggregate: give --method NAME=RUN_FOLDERS, --controllers and/or --evaluation")
    previous = aggregate.load(args.add_to) if args.add_to else None
    if previous is not None and (args.seeds or args.max_steps is not None or args.tier is not None):
        raise ValueError(
            f"--add-to {args.add_to}: its tier ({previous['tier']}), seeds and episode length are used; "
            "do not give --tier, --seeds or --max-steps with it"
        )
    tier = previous["tier"] if previous else (args.tier or "harsh-v1")
    seeds = previous["seeds"] if previous else (parse_seeds(args.seeds) if args.seeds else None)
    max_steps = previous.get("max_steps") if previous else args.max_steps
    result = previous
    if methods or args.controllers:
        new = aggregate.evaluate_runs(tier, methods, args.controllers or [], seeds,
                                      best=not args.last, max_steps=max_steps, progress=not args.quiet)  # fmt: skip
        result = new if result is None else aggregate.merge(result, new)
    for name, paths in files.items():
        one = aggregate.from_evaluations(name, paths)
        result = one if result is None else aggregate.merge(result, one)
    base = args.base if args.base in result["methods"] else None
    if args.reps < 100:
        raise ValueError(f"--reps {args.reps}: use at least 100 bootstrap resamples (default {aggregate.REPS})")
    paths = aggregate.write(result, args.out or f"out/aggregate/{result['tier']}", base, reps=args.reps)
    print(paths["md"].read_text())
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _agent_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--residual-base", default=None, help="base controller of a residual agent zip (or 'none')")
    p.add_argument("--scale", type=float, default=None, help="residual authority of a residual agent zip")
    p.add_argument("--decision-period", type=int, default=None, help="control ticks per agent decision")
    p.add_argument("--algo", default=None, help="SB3 algorithm of the zip (default: read from the zip)")
    p.add_argument("--batch-size", type=int, default=128, help="seeds per vector env (default 128)")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes to run the seeds in (default 1); the same results, for policies that cost far more "
        "than the env (mpc, oracle, --shield)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``exo-gym``."""
    parser = _Parser(prog="exo-gym", description="exo-gym: EHA exoskeleton knee benchmark and baselines")
    parser.add_argument("--list", action="store_true", help="list the available controllers and agents and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    p = sub.add_parser("paper", help="run the paper scenario with every controller; write figures and metrics.json")
    p.add_argument("--out", default="out/paper", help="output directory (default: out/paper)")
    p.add_argument("--seed", type=int, default=0, help="reset seed (draws the rand(1) leakage terms; default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length in control periods (default 20000)")
    p.add_argument("--controllers", nargs="+", default=None, help="subset of controllers to run (default: all)")
    p.add_argument(
        "--tier",
        choices=("ideal", "realistic", "harsh", "realistic-v1", "harsh-v1", "harsh-v2"),
        default="ideal",
        help="the chain behind the paper's episode: ideal (the reproduction, default) or a tier",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_paper)
    e = sub.add_parser("evaluate", help="one policy, one episode per seed; aggregate and per-seed metrics")
    e.add_argument("--controller", default=None, help="controller or shipped agent name (see --list)")
    e.add_argument("--agent", default=None, help="an SB3 zip, a run folder or an RL Zoo run folder")
    e.add_argument("--tier", "--scenario", dest="tier", default="random", help="protocol tier (default: random)")
    e.add_argument(
        "--seeds", default=None, help="'A-B' (inclusive) or 'A' (default: the tier's benchmark seeds 1000-1099)"
    )
    e.add_argument("--max-steps", type=int, default=None, help="episode length in control periods (default 20000)")
    e.add_argument("--shield", default=None, choices=("mpc",),
                   help="a safety filter around the policy (mpc: the predictive filter of baselines.shield)")  # fmt: skip
    e.add_argument("--reference", default="blf-ftc", help="policy the score is normalised to ('none': no score)")
    e.add_argument("--json", action="store_true", help="print one strict-JSON object (aggregates and per-seed list)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    _agent_options(e)
    e.set_defaults(func=cmd_evaluate)
    b = sub.add_parser("benchmark", help="every method on the tier's held-out benchmark seeds")
    b.add_argument(
        "--tier",
        default="random",
        help="protocol tier: paper, random, realistic, harsh, realistic-v1, harsh-v1, harsh-v2 (default random)",
    )
    b.add_argument("--seeds", default=None, help="'A-B' (default: the tier's benchmark seeds 1000-1099)")
    b.add_argument("--out", default=None, help="output directory (default: out/benchmark/<tier>)")
    b.add_argument("--controllers", nargs="+", default=None, help="subset of methods (default: all, see --list)")
    b.add_argument("--agent", nargs="+", default=None, help="your own agents: SB3 zips or run folders, added")
    b.add_argument("--max-steps", type=int, default=None, help="episode length (default: the protocol's 20000)")
    b.add_argument("--shield", default=None, choices=("mpc",),
                   help="also run every method that is not privileged inside this safety filter, as <method>+shield")  # fmt: skip
    b.add_argument("--results", nargs="+", default=None, metavar="[NAME=]FILE[,FILE]",
                   help="rows computed earlier: 'exo-gym evaluate --json' files of this tier, seeds and length "
                   "(a method's seed ranges joined by ','), added without running them again")  # fmt: skip
    b.add_argument("--add-to", default=None, metavar="BENCHMARK",
                   help="an earlier benchmark.json (or its folder): keep its rows, add the new ones (written there "
                   "unless --out)")  # fmt: skip
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    _agent_options(b)
    b.set_defaults(func=cmd_benchmark)
    c = sub.add_parser("compare", help="methods of a benchmark against a base, paired by seed")
    c.add_argument("benchmark", help="a benchmark.json or the folder that holds it")
    c.add_argument("--base", default="blf-chain", help="the method compared against (default blf-chain)")
    c.add_argument("--methods", nargs="+", default=None, help="methods to compare (default: all others)")
    c.add_argument("--json", action="store_true", help="print strict JSON instead of a markdown table")
    c.set_defaults(func=cmd_compare)
    a = sub.add_parser("aggregate", help="learned methods over their training seeds: IQM, 95 %% intervals (rliable)")
    a.add_argument("--tier", default=None, help="protocol tier (default harsh-v1)")
    a.add_argument("--method", action="append", default=None, metavar="NAME=RUNS",
                   help="a learned method and its run folders (a glob, or paths joined by ','); repeat per method")  # fmt: skip
    a.add_argument("--controllers", nargs="+", default=None, help="scripted controllers to include (one run each)")
    a.add_argument("--base", default="blf-chain", help="the method P(improvement) is over (default blf-chain)")
    a.add_argument("--seeds", default=None, help="'A-B' (default: the tier's benchmark seeds 1000-1099)")
    a.add_argument("--max-steps", type=int, default=None, help="episode length (default: the protocol's 20000)")
    a.add_argument("--last", action="store_true", help="each run's last model instead of its best_model.zip")
    a.add_argument("--out", default=None, help="output directory (default: out/aggregate/<tier>)")
    a.add_argument("--reps", type=int, default=2000, help="bootstrap resamples (default 2000)")
    a.add_argument("--quiet", action="store_true", help="no progress bars")
    a.add_argument("--add-to", default=None, metavar="AGGREGATE",
                   help="an earlier aggregate.json (or its folder): keep its methods, evaluate only the new ones")  # fmt: skip
    a.add_argument("--evaluation", action="append", default=None, metavar="NAME=FILE",
                   help="a one-run method from 'exo-gym evaluate --json' output (files joined by ','); repeatable")  # fmt: skip
    a.set_defaults(func=cmd_aggregate)
    return parser


def _errors() -> tuple[type[BaseException], ...]:
    import gymnasium.error
    import yaml

    return (ValueError, OSError, gymnasium.error.Error, yaml.YAMLError, ImportError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``exo-gym`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list:
        for name in policy_names():
            print(name)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "max_steps", None) is not None and args.max_steps < 1:
        parser.error(f"argument --max-steps: must be a positive integer, got {args.max_steps}")
    try:
        return int(args.func(args))
    except _errors() as exc:
        parser.error(str(exc) or type(exc).__name__)
    return 1  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
