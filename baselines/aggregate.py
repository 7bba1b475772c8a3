"""Results over training seeds: interquartile means, stratified bootstrap intervals, probability of improvement.

One learned method is several training runs (seeds); each is evaluated on the same
benchmark episodes (seeds 1000-1099). Its per-episode scores form a matrix of runs x
episodes, rliable's "runs x tasks" (Agarwal et al., NeurIPS 2021), and every statistic
here is rliable's:

* the **interquartile mean** (IQM) over all runs x episodes of the violation fraction and
  of the RMS error;
* **95 % intervals** by stratified bootstrap (``rliable.library.get_interval_estimates``,
  percentile method, 2000 resamples) over runs *and* episodes (``task_bootstrap=True``):
  the benchmark episodes are a sample of the tier's draws, so their uncertainty counts,
  and a deterministic scripted controller (one "run") gets an interval from them too;
* **CVaR-10** of the RMS error (the mean of the worst 10 % of episodes) per run, then the
  mean over runs with the same bootstrap;
* the **success rate** (episodes that never left the bound and did not terminate);
* the **probability of improvement** over a base method,
  ``P(X > Y)`` on the in-bound fraction ``1 - violation fraction`` per episode
  (rliable's ``metrics.probability_of_improvement``, here vectorised), with its interval
  from the same stratified bootstrap over runs and episodes (:func:`pair_interval`);
* **performance profiles** (``rliable.library.create_performance_profile``): the fraction
  of runs x episodes whose in-bound fraction exceeds tau.

``exo-gym aggregate`` runs this from the command line and writes ``aggregate.json``,
``aggregate.md`` and ``profile.png``; :func:`format_table` turns the JSON into the table.
"""

from __future__ import annotations

import glob
import json
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "REPS",
    "collect",
    "evaluate_runs",
    "format_table",
    "from_benchmark",
    "load",
    "pair_interval",
    "probability_of_improvement",
    "profile_figure",
    "score_matrix",
    "summarise",
    "write",
]

#: Bootstrap resamples (rliable's default is 50000; 2000 gives the intervals to ~2 digits).
REPS = 2000


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError:  # pragma: no cover - the [train] extra has it
        raise ImportError("the aggregate statistics need rliable: pip install -e '.[train]'") from None
    return library, metrics


def collect(patterns: Sequence[str]) -> list[Path]:
    """The run folders that ``patterns`` (paths or globs) name, sorted; a pattern naming nothing is an error."""
    runs: list[Path] = []
    for pattern in patterns:
        found = sorted(Path(p) for p in glob.glob(pattern)) or ([Path(pattern)] if Path(pattern).exists() else [])
        if not found:
            raise FileNotFoundError(f"no run folder matches {pattern!r}")
        runs += found
    return runs


def evaluate_runs(
    tier: str,
    methods: Mapping[str, Sequence[str | Path]],
    controllers: Sequence[str] = (),
    seeds: Sequence[int] | None = None,
    *,
    best: bool = True,
    max_steps: int | None = None,
    progress: bool = False,
    log: Any = print,
) -> dict[str, Any]:
    """Evaluate every run of every learned method, and each scripted controller, on ``seeds`` of ``tier``.

    Args:
        tier: a protocol tier (``baselines.protocol``), e.g. ``"harsh-v1"``.
        methods: a method's name -> its run folders (one per training seed).
        controllers: scripted controllers (or other policy names) to include, one run each.
        seeds: default: the tier's benchmark seeds.
        best: load each run's ``best_model.zip`` (selected on the evaluation seeds 5000-5009).
        max_steps: default: the protocol's episode length.
        progress: tqdm bars.
        log: where a line per run goes (None: nowhere).

    Returns:
        ``{"tier", "seeds", "max_steps", "methods": {name: {"runs": [...], "per_run": [[per-seed dicts]]}}}``.
    """
    import gymnasium as gym

    import exo_gym
    from baselines.agents import load_agent
    from baselines.evaluation import evaluate
    from baselines.protocol import get_tier

    t = get_tier(tier)
    seed_list = list(t.benchmark_seeds if seeds is None else seeds)
    out: dict[str, Any] = {"tier": t.name, "seeds": seed_list, "max_steps": max_steps, "methods": {}}
    jobs: list[tuple[str, str, Any]] = [(c, c, c) for c in controllers]
    for name, runs in methods.items():
        if not runs:
            raise ValueError(f"method {name!r} has no runs")
        env = gym.make(exo_gym.ENV_ID, scenario=t.scenario)
        jobs += [(name, str(r), load_agent(r, env, best=best, name=f"{name}[{i}]")) for i, r in enumerate(runs)]
    for name, run, policy in jobs:
        t0 = time.perf_counter()
        res = evaluate(policy, t.name, seed_list, max_steps=max_steps, reference=None, name=name, progress=progress)
        entry = out["methods"].setdefault(name, {"runs": [], "per_run": []})
        entry["runs"].append(run)
        entry["per_run"].append([_episode(r) for r in res["per_seed"]])
        if log is not None:
            log(
                f"{name} {run}: violation fraction {res['violation_fraction']:.4f}, rmse {res['rmse_m'] * 1e3:.3f} mm "
                f"({time.perf_counter() - t0:.0f} s)"
            )
    return out


def _episode(r: Mapping[str, Any]) -> dict[str, Any]:
    keys = ("seed", "rmse_m", "violation_fraction", "success", "terminated", "n_steps")
    return {k: r[k] for k in keys if k in r}


def from_benchmark(bench: Mapping[str, Any]) -> dict[str, Any]:
    """A ``benchmark.json`` (every method one run) in :func:`evaluate_runs`' form."""
    methods = {n: {"runs": [n], "per_run": [[_episode(r) for r in rows]]} for n, rows in bench["per_seed"].items()}
    return {"tier": bench.get("tier"), "seeds": list(bench.get("seeds", [])), "max_steps": None, "methods": methods}


def from_evaluations(name: str, paths: Sequence[str | Path]) -> dict[str, Any]:
    """One run of ``name`` from ``exo-gym evaluate --json`` outputs (e.g. seed ranges run in parallel processes).

    The files' episodes are joined and sorted by seed; they must be of one tier and one
    episode length, and no seed may appear twice.
    """
    rows: list[dict[str, Any]] = []
    tiers, steps = set(), set()
    from baselines.benchmark import _read_json

    for path in paths:
        p = Path(path)
        data = _read_json(p, "evaluation (exo-gym evaluate --json writes it)")
        if "per_seed" not in data:
            raise ValueError(f"{p} is not an evaluation (exo-gym evaluate --json writes it): no 'per_seed' list")
        tiers.add(data.get("tier", data.get("scenario")))
        steps.add(data.get("max_steps"))
        rows += [_episode(r) for r in data["per_seed"]]
    if len(tiers) > 1 or len(steps) > 1:
        raise ValueError(
            f"{name}: the evaluation files mix tiers {sorted(map(str, tiers))} or lengths {sorted(map(str, steps))}"
        )
    seeds = [r["seed"] for r in rows]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{name}: a seed appears in more than one evaluation file")
    rows.sort(key=lambda r: r["seed"])
    return {
        "tier": tiers.pop(),
        "seeds": sorted(seeds),
        "max_steps": steps.pop(),
        "methods": {name: {"runs": [str(p) for p in paths], "per_run": [rows]}},
    }


def _length(max_steps: Any) -> int:
    """An evaluation's episode length: None is the protocol's."""
    from baselines.protocol import EPISODE_STEPS

    return EPISODE_STEPS if max_steps is None else int(max_steps)


def merge(first: Mapping[str, Any], second: Mapping[str, Any]) -> dict[str, Any]:
    """The methods of two evaluations on the same tier and seeds in one (a method in both is an error)."""
    if first["tier"] != second["tier"] or list(first["seeds"]) != list(second["seeds"]):
        raise ValueError(
            f"cannot merge evaluations of {first['tier']} on {len(first['seeds'])} seeds and {second['tier']} on "
            f"{len(second['seeds'])} seeds: the tier and the seeds must be the same"
        )
    steps = {_length(first.get("max_steps")), _length(second.get("max_steps"))}
    if len(steps) > 1:
        raise ValueError(f"cannot merge evaluations of different episode lengths {sorted(steps)}")
    both = set(first["methods"]) & set(second["methods"])
    if both:
        raise ValueError(f"methods in both evaluations: {sorted(both)}")
    return {**first, "methods": {**first["methods"], **second["methods"]}}


def load(path: str | Path) -> dict[str, Any]:
    """An ``aggregate.json`` (or its folder) in :func:`evaluate_runs`' form."""
    p = Path(path)
    p = p / "aggregate.json" if p.is_dir() else p
    if not p.is_file():
        raise FileNotFoundError(f"no aggregate.json at {path}")
    data = json.loads(p.read_text(encoding="utf-8"))
    if not isinstance(data, Mapping) or "evaluation" not in data:
        raise ValueError(f"{p} is not an aggregate.json (exo-gym aggregate writes it): no 'evaluation' object")
    return data["evaluation"]


def score_matrix(result: Mapping[str, Any], method: str, metric: str) -> np.ndarray:
    """The runs x episodes matrix of ``metric`` (a per-seed key, e.g. ``violation_fraction``) of ``method``."""
    per_run = result["methods"][method]["per_run"]
    return np.array([[float(ep[metric]) for ep in run] for run in per_run])


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """The probability of improvement of rliable's ``metrics``, vectorised: ``P(X > Y)`` per task (ties 1/2), mean over tasks.

    rliable computes each task's Mann-Whitney U with ``scipy.stats.mannwhitneyu`` in a Python
    loop, ~0.1 ms a task: 100 tasks x 2000 bootstrap resamples took minutes per pair. U / (n_x
    n_y) is the fraction of run pairs with x > y plus half the ties, computed here for all
    tasks at once (equal to rliable's to rounding; tested).
    """
    x, y = np.asarray(scores_x, float)[:, None, :], np.asarray(scores_y, float)[None, :, :]
    return float(((x > y).mean(axis=(0, 1)) + 0.5 * (x == y).mean(axis=(0, 1))).mean())


def pair_interval(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0) -> list[float]:
    """95 % percentile interval of :func:`probability_of_improvement` under a stratified bootstrap over runs and tasks.

    The same resampling as ``get_interval_estimates(..., task_bootstrap=True)`` for one
    matrix: the tasks (episodes) drawn with replacement, then within each drawn task the runs
    of ``x`` and of ``y``, independently. rliable's own pair bootstrap
    (``StratifiedIndependentBootstrap``) resamples runs only, which leaves a one-run
    (scripted) method without an interval.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must hold the same tasks (columns), got {x.shape} and {y.shape}")
    rng = np.random.default_rng(seed)
    (nx, t), ny = x.shape, y.shape[0]
    stats = np.empty(reps)
    for r in range(reps):
        tasks = rng.integers(0, t, t)
        xs = x[rng.integers(0, nx, (nx, t)), tasks[None, :]]
        ys = y[rng.integers(0, ny, (ny, t)), tasks[None, :]]
        stats[r] = probability_of_improvement(xs, ys)
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return [float(lo), float(hi)]


def _cvar10(x: np.ndarray) -> float:
    """Mean of the worst (largest) 10 % of the values in each row, averaged over rows."""
    k = max(1, int(np.ceil(0.1 * x.shape[1])))
    return float(np.sort(x, axis=1)[:, -k:].mean())


def summarise(result: Mapping[str, Any], base: str | None = None, reps: int = REPS, seed: int = 0) -> dict[str, Any]:
    """Point estimates and 95 % intervals per method (module docstring); ``base``: the method P(improvement) is over."""
    library, metrics = _rliable()
    names = list(result["methods"])
    if base is not None and base not in names:
        raise ValueError(f"base {base!r} is not among the methods {names}")

    def interval(scores: dict[str, np.ndarray], func) -> tuple[dict, dict]:
        with warnings.catch_warnings():  # arch 7 deprecates the random_state that rliable 1.2 passes
            warnings.simplefilter("ignore", FutureWarning)
            return library.get_interval_estimates(
                scores, func, reps=reps, task_bootstrap=True, random_state=np.random.RandomState(seed)
            )

    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    viol = {n: score_matrix(result, n, "violation_fraction") for n in names}
    rmse = {n: score_matrix(result, n, "rmse_m") for n in names}
    success = {n: score_matrix(result, n, "success") for n in names}
    summary: dict[str, Any] = {}
    estimates = {
        "violation_fraction_iqm": interval(viol, iqm),
        "rmse_m_iqm": interval(rmse, iqm),
        "rmse_cvar10_m": interval(rmse, lambda x: np.array([_cvar10(x)])),
        "success_rate": interval(success, lambda x: np.array([x.mean()])),
    }
    for n in names:
        s: dict[str, Any] = {"runs": len(viol[n]), "episodes": int(viol[n].shape[1])}
        for key, (point, ci) in estimates.items():
            s[key] = float(point[n][0])
            s[f"{key}_ci"] = [float(ci[n][0, 0]), float(ci[n][1, 0])]
        summary[n] = s
    if base is not None:
        pairs = {n: (1.0 - viol[n], 1.0 - viol[base]) for n in names if n != base}
        for n, (x, y) in pairs.items():
            summary[n]["p_improvement"] = probability_of_improvement(x, y)
            summary[n]["p_improvement_ci"] = pair_interval(x, y, reps, seed)
    return {"tier": result["tier"], "base": base, "reps": reps, "methods": summary}


def format_table(summary: Mapping[str, Any]) -> str:
    """The Markdown table of :func:`summarise`'s result."""
    base = summary.get("base")
    head = (
        "| method | runs | violation fraction, IQM [95 % CI] | RMS error, IQM [mm] | CVaR-10 RMS [mm] | success "
        f"| P(improvement over {base}) |"
        if base
        else "| method | runs | violation fraction, IQM [95 % CI] | RMS error, IQM [mm] | CVaR-10 RMS [mm] | success |"
    )
    from baselines.policies import PRIVILEGED

    bound = next((n for n in summary["methods"] if n in PRIVILEGED), None)
    if bound is not None:  # a privileged bound in the table: each method's distance to it
        head += f" gap to {bound} (violation IQM) |"
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for n, s in summary["methods"].items():
        ci = lambda key, scale=1.0, digits=3, s=s: _ci(s, key, scale, digits)  # noqa: E731
        label = f"{n} (privileged: a bound, not a method)" if n in PRIVILEGED else n
        cells = [label, str(s["runs"]), ci("violation_fraction_iqm"), ci("rmse_m_iqm", 1e3), ci("rmse_cvar10_m", 1e3),
                 ci("success_rate", 1.0, 2)]  # fmt: skip
        if base:
            cells.append("–" if n == base else ci("p_improvement", 1.0, 2))
        if bound is not None:
            gap = s["violation_fraction_iqm"] - summary["methods"][bound]["violation_fraction_iqm"]
            cells.append("–" if n == bound else f"{gap:+.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ci(s: Mapping[str, Any], key: str, scale: float, digits: int) -> str:
    lo, hi = s[f"{key}_ci"]
    return f"{s[key] * scale:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The fraction of ``scores`` (all runs x episodes) above each of ``taus``: rliable's score distribution.

    The same numbers as ``rliable.library.score_distributions`` (a count over the same
    size, so bit for bit), in one array comparison: rliable's is an ``np.vectorize`` over
    ``taus``: a profile of two methods at 101 thresholds and 2000 resamples took 17-21 s
    with it and 0.9-2.0 s with this one (4 and 500 scores per method, the 2-core reference
    machine at about half its usual speed).
    """
    flat = np.asarray(scores, dtype=np.float64).reshape(-1)
    return np.mean(flat[:, None] > np.asarray(taus, dtype=np.float64)[None, :], axis=0)


def profile_figure(result: Mapping[str, Any], path: str | Path, title: str = "", reps: int = REPS) -> Path:
    """Performance profiles of the in-bound fraction (rliable), with 95 % bands; saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    library, _ = _rliable()
    names = list(result["methods"])
    scores = {n: 1.0 - score_matrix(result, n, "violation_fraction") for n in names}
    taus = np.linspace(0.0, 1.0, 101)
    profiles, cis = library.create_performance_profile(scores, taus, custom_profile_func=score_distribution, reps=reps)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for n in names:
        ax.plot(taus, profiles[n], label=n)
        ax.fill_between(taus, cis[n][0], cis[n][1], alpha=0.2)
    ax.set_xlabel(r"in-bound fraction $\tau$ (1 - violation fraction)")
    ax.set_ylabel(r"fraction of runs x episodes above $\tau$")
    ax.set_title(title or f"tier {result['tier']}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write(result: Mapping[str, Any], out: str | Path, base: str | None, reps: int = REPS) -> dict[str, Path]:
    """``aggregate.json`` (the evaluation and the summary), ``aggregate.md`` and ``profile.png`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(result, base, reps=reps)
    (out / "aggregate.json").write_text(json.dumps({"evaluation": result, "summary": summary}, indent=1))
    text = (
        f"Tier `{result['tier']}`, {len(result['seeds'])} benchmark episodes per run; IQM and 95 % stratified "
        f"bootstrap intervals over runs x episodes (rliable, {summary['reps']} resamples).\n\n" + format_table(summary)
    )
    (out / "aggregate.md").write_text(text + "\n")
    return {
        "json": out / "aggregate.json",
        "md": out / "aggregate.md",
        "profile": profile_figure(result, out / "profile.png", reps=reps),
    }
