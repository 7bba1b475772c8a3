"""Batched evaluation: one policy on many seeds through the native vector env.

:func:`evaluate` is the library call behind ``exo-gym evaluate`` and ``exo-gym benchmark``::

    from baselines.evaluation import evaluate

    res = evaluate("blf-ftc", tier="random")                    # the 100 benchmark seeds
    res = evaluate(my_sb3_model, tier="random", seeds=range(1000, 1010))
    res = evaluate("path/to/model.zip", residual_base="blf-ftc", scale=0.02, decision_period=10)

Sub-env ``i`` of one :class:`exo_gym.vector.ExoKneeEHAVectorEnv` runs seed ``seeds[i]``
(``reset(seed=[...])`` reproduces a single env seeded the same, bit for bit) for exactly
its first episode: the policy sees the stacked observations ``(N, 8)`` at every step,
an env's record stops at its termination or truncation, and after that its action is
replaced by 0 (the vector env's NEXT_STEP autoreset starts a new episode there, which is
never recorded). A policy with a ``set_active(rows)`` method (``mpc``, ``oracle``, the
safety filter: Python loops over the envs) is told which envs are still running and
computes only those; a vectorised policy computes every row, finished ones included. Per-episode results equal :func:`baselines.runner.run_episode` on the
same seeds (bit for bit for the scripted controllers).
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import warnings
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from baselines.metrics import RECORD_KEYS, aggregate, episode_metrics
from baselines.policies import (
    POLICIES,
    _label,
    _predict_call,
    _reset_policy,
    check_policy_spec,
    make_policy,
    policy_names,
    register_policy,
)
from baselines.protocol import PROTOCOL_ENV_KWARGS, get_tier
from exo_gym._validate import validate_actions

__all__ = [
    "DEFAULT_BATCH",
    "POLICIES",
    "REFERENCE",
    "evaluate",
    "make_policy",
    "policy_names",
    "register_policy",
    "run_batch",
]

#: Seeds per vector env (below the kernels' threading threshold of 256).
DEFAULT_BATCH = 128
#: The policy the ``score`` is normalised to.
REFERENCE = "blf-ftc"


def _make_vec(scenario: str, n: int, max_steps: int, env_kwargs: Mapping[str, Any] | None) -> Any:
    """The evaluation's vector env: the protocol's env arguments (``PROTOCOL_ENV_KWARGS``), then ``env_kwargs``."""
    from exo_gym.vector import ExoKneeEHAVectorEnv

    kwargs = {**PROTOCOL_ENV_KWARGS, **dict(env_kwargs or {})}
    return ExoKneeEHAVectorEnv(num_envs=n, max_episode_steps=max_steps, scenario=scenario, **kwargs)


def run_batch(
    policy: Any,
    seeds: Sequence[int],
    *,
    scenario: str = "random",
    max_steps: int = 20000,
    keys: Iterable[str] | None = RECORD_KEYS,
    env_kwargs: Mapping[str, Any] | None = None,
    progress: Any = None,
    venv: Any = None,
) -> list[dict[str, Any]]:
    """Run the first episode of every seed at once; return one record per seed.

    Args:
        policy: an object with SB3's ``predict`` over a batch ``(N, 8)`` (``episode_start``
            and ``deterministic=True`` are passed when it accepts them; ``reset(N)`` is
            called first when it has one).
        seeds: one seed per sub-env.
        scenario: exo_gym scenario.
        max_steps: truncation horizon (control periods).
        keys: info keys to record (None: every key the env reports).
        env_kwargs: further arguments of the vector env.
        progress: a tqdm bar to advance by env-steps, or None.
        venv: an existing vector env with ``len(seeds)`` sub-envs to use instead.

    Returns:
        Records like :func:`baselines.runner.run_episode`'s: arrays of length
        ``n_steps + 1`` (index 0 the reset state) for each key and ``action`` (NaN at 0),
        plus ``terminated``, ``n_steps``, ``k_c`` and ``seed``. The arrays are views into
        one buffer per key.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds must not be empty")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    own = venv is None
    set_active = None
    if own:
        venv = _make_vec(scenario, n, int(max_steps), env_kwargs)
    try:
        obs, info = venv.reset(seed=seeds)
        names = [k for k in info if not k.startswith("_") and k != "k_c"] if keys is None else list(keys)
        missing = [k for k in names if k not in info]
        if missing:
            raise ValueError(f"the env reports no info key(s) {missing}")
        buf = {k: np.empty((max_steps + 1, n)) for k in names}
        actions = np.full((max_steps + 1, n), np.nan)
        for k in names:
            buf[k][0] = info[k]
        k_c = np.asarray(info["k_c"], dtype=float) if "k_c" in info else np.full(n, float(venv.k_c))
        _reset_policy(policy, n)
        call = _predict_call(policy)
        # a policy with set_active(rows) computes only the envs whose episode is still running
        set_active = getattr(policy, "set_active", None)
        if not callable(set_active):
            set_active = None
        if set_active is not None:
            set_active(None)
        start = np.ones(n, dtype=bool)
        no_start = np.zeros(n, dtype=bool)
        done = np.zeros(n, dtype=bool)
        n_steps = np.zeros(n, dtype=np.int64)
        terminated = np.zeros(n, dtype=bool)
        pending = 0
        step = 0
        for step in range(1, max_steps + 1):
            a = _checked_actions(call(obs, start), n, policy)
            start = no_start
            actions[step] = a[:, 0]
            if done.any():
                a = a.copy()
                a[done] = 0.0
            obs, _, term, trunc, info = venv.step(a)
            for k in names:
                buf[k][step] = info[k]
            ended = (term | trunc) & ~done
            pending += n - int(done.sum())
            if ended.any():
                n_steps[ended] = step
                terminated[ended] = term[ended]
                done |= ended
                if set_active is not None and not done.all():
                    set_active(~done)
            if progress is not None and (step % 500 == 0 or done.all()):
                progress.update(pending)
                pending = 0
            if done.all():
                break
        if not done.all():  # pragma: no cover - the vector env truncates at max_steps
            raise RuntimeError("some episodes neither terminated nor truncated within max_steps")
    finally:
        if set_active is not None:
            set_active(None)
        if own:
            venv.close()
    records = []
    for j, seed in enumerate(seeds):
        m = int(n_steps[j])
        rec: dict[str, Any] = {k: buf[k][: m + 1, j] for k in names}
        rec["action"] = actions[: m + 1, j]
        rec["terminated"] = bool(terminated[j])
        rec["n_steps"] = m
        rec["k_c"] = float(k_c[j])
        rec["seed"] = seed
        records.append(rec)
    return records


_F32_MAX = float(np.finfo(np.float32).max)


def _checked_actions(raw: Any, n: int, policy: Any) -> np.ndarray:
    """A policy's output under ``env.step``'s action contract, as ``(n, 1)`` float32; the error names the policy.

    Real numbers only (no strings, bools, complex or objects), shape ``(n,)`` or ``(n, 1)``,
    finite. A finite value beyond float32's range becomes float32's largest value of its sign
    (the env clips it to [-1, 1] like any other out-of-range action), not inf.
    """
    try:
        a = validate_actions(raw, n)
    except ValueError as exc:
        raise ValueError(f"policy {_label(policy)!r} returned an invalid action for {n} env(s): {exc}") from None
    return np.clip(a, -_F32_MAX, _F32_MAX).astype(np.float32).reshape(n, 1)


@contextlib.contextmanager
def _torch_threads(n: int | None):
    """Run torch on ``n`` intra-op threads (restored afterwards); no-op without torch or with None.

    Tiny MLPs on a batch of ~100 rows gain nothing from threads, and on a loaded 2-core
    machine torch's thread pool makes each call orders of magnitude slower (measured:
    tanh on 100x64 takes 1 ms with 2 threads under load, 3 us with 1).
    """
    torch = sys.modules.get("torch")
    if n is None or torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _copy_record(rec: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in rec.items()}


def _chunks(seeds: Sequence[int], size: int) -> list[list[int]]:
    return [list(seeds[i : i + size]) for i in range(0, len(seeds), size)]


def _seed_list(seeds: Any) -> list[int]:
    """``seeds`` as a list of integers >= 0 (an iterable of integers; a string or a float is refused)."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"seeds must be a list of non-negative integers, got seeds={seeds!r}")
    out = list(seeds)
    bad = [s for s in out if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)) or s < 0]
    if not out or bad:
        raise ValueError(f"seeds must be a non-empty list of non-negative integers, got {bad[:5] or out}")
    return [int(s) for s in out]


def evaluate(
    policy: Any,
    tier: str = "random",
    seeds: Iterable[int] | None = None,
    *,
    max_steps: int | None = None,
    reference: str | Sequence[Mapping[str, Any]] | None = REFERENCE,
    residual_base: str | None = None,
    scale: float | None = None,
    decision_period: int | None = None,
    algo: str | None = None,
    name: str | None = None,
    batch_size: int = DEFAULT_BATCH,
    progress: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    keep_records: bool | Iterable[int] = False,
    torch_threads: int | None = 1,
    shield: str | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``seeds`` of ``tier``: aggregates and per-seed metrics.

    Args:
        policy: a policy spec of :func:`make_policy` (a name, a path, or an object with
            ``predict``).
        tier: a tier of :mod:`baselines.protocol` (its scenario and episode length).
        seeds: default: the tier's benchmark seeds (1000-1099). A repeated seed runs its
            episode again and counts again (with a warning).
        max_steps: default: the protocol's episode length (20000). Shorter runs are
            not the protocol; the result says so (``protocol`` is False).
        reference: the policy ``score`` is normalised to (default blf-ftc), or its
            per-seed list from an earlier call on the same seeds, or None (no score).
        residual_base: base controller of an agent given as a bare zip (see
            :func:`baselines.agents.load_agent`), or of a policy object to run residually.
        scale: residual authority (with ``residual_base``).
        decision_period: control ticks per agent decision (with ``residual_base``).
        algo: SB3 algorithm of a zip (default: read from it).
        name: label in the result (default: the policy's).
        batch_size: seeds per vector env.
        progress: show a tqdm bar over env-steps.
        env_kwargs: further arguments of the env, over the protocol's own (``PROTOCOL_ENV_KWARGS``,
            ``exact_sines=True``); not the protocol when given.
        keep_records: also return the per-seed records (``records``): True for all, or
            the seeds whose records to keep (copied out of the batch buffers).
        torch_threads: torch's intra-op threads during the run (None: leave as is).
        shield: a safety filter around the policy (:mod:`baselines.shield`, ``"mpc"``); the
            result then also holds ``shield``, ``shield_intervention_rate`` and its counts
            ``shield_interventions`` / ``shield_periods`` (the control periods of the recorded
            episodes: one per env-step up to each episode's end).
        workers: processes to run the seeds in (default 1: this process). With ``n > 1`` the
            seeds are cut into shares of a few seeds that ``n`` fresh processes (``spawn``) take
            as they become free, each share building the policy (a spec that pickles: a name, a
            path, or a picklable object) and its own vector env; the per-seed results are the
            same as in one process, bit for bit, in the order of ``seeds``. Worth it where the
            policy costs far more than the env (``mpc``, ``oracle``, ``shield``: a Python loop
            over the envs); each process costs a few seconds to start.

    Returns:
        ``{"policy", "tier", "scenario", "seeds", "max_steps", "protocol", "reference",
        "wall_clock_s", <the aggregates of baselines.metrics.aggregate>, "per_seed": [...]}``.
    """
    t = get_tier(tier)
    seed_list = _seed_list(t.benchmark_seeds if seeds is None else seeds)
    repeated = sorted(s for s, k in Counter(seed_list).items() if k > 1)
    if repeated:
        warnings.warn(
            f"seeds repeat {repeated[:10]}{' ...' if len(repeated) > 10 else ''}: each repeat runs the same "
            f"episode again and counts as one more episode in the aggregates ({len(seed_list)} episodes, "
            f"{len(set(seed_list))} distinct seeds)",
            UserWarning,
            stacklevel=2,
        )
    steps = t.episode_steps if max_steps is None else max_steps
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    keep = keep_records if isinstance(keep_records, bool) else {int(k) for k in keep_records}
    if isinstance(reference, str):
        check_policy_spec(reference, "reference")  # a typo fails now, not after the run
    if shield is not None:
        from baselines.shield import SHIELDS

        if shield not in SHIELDS:
            raise ValueError(f"unknown shield {shield!r}; valid choices are {sorted(SHIELDS)}")
    t0 = time.perf_counter()
    run = {
        "policy": policy, "scenario": t.scenario, "steps": int(steps), "batch_size": int(batch_size),
        "env_kwargs": env_kwargs, "keep": keep, "torch_threads": torch_threads, "shield": shield,
        "options": {"residual_base": residual_base, "scale": scale, "decision_period": decision_period, "algo": algo},
    }  # fmt: skip
    n_workers = _check_workers(workers, len(seed_list))
    bar = _LazyBar(len(seed_list) * int(steps)) if progress else None
    try:
        if n_workers == 1:
            part = _run_seeds(run, seed_list, bar)
        else:
            part = _run_in_processes(run, seed_list, n_workers, bar)
    finally:
        if bar is not None:
            bar.close()
    label = name or part["label"]
    per_seed, records = part["per_seed"], part["records"]
    wall = time.perf_counter() - t0
    ref_per: Sequence[Mapping[str, Any]] | None = None
    ref_name = None
    if isinstance(reference, str):
        ref_name = reference
        if isinstance(policy, str) and policy == reference:
            ref_per = per_seed
        else:
            ref_per = evaluate(
                reference,
                tier,
                seed_list,
                max_steps=steps,
                reference=None,
                batch_size=batch_size,
                env_kwargs=env_kwargs,
            )["per_seed"]
    elif reference is not None:
        ref_name, ref_per = "given", list(reference)
    out: dict[str, Any] = {
        "policy": label,
        "controller": label,
        "tier": t.name,
        "scenario": t.scenario,
        "seeds": seed_list,
        "max_steps": int(steps),
        "protocol": t.is_protocol(seed_list, steps, env_kwargs),
        "reference": ref_name,
        "wall_clock_s": wall,
        **aggregate(per_seed, ref_per),
        "per_seed": per_seed,
    }
    if shield is not None:
        out["shield"] = shield
        out["shield_intervention_rate"] = part["interventions"] / part["periods"] if part["periods"] else math.nan
        out["shield_interventions"] = int(part["interventions"])
        out["shield_periods"] = int(part["periods"])
    timing = _controller_timing(part["timing"])
    if timing:
        out["controller_timing"] = timing
    if keep:
        out["records"] = records
    if n_workers > 1:
        out["workers"] = n_workers
    return out


def _timing_of(policy: Any) -> dict[str, Any]:
    """A controller's recorded times, where it keeps them (``mpc``, ``oracle``, the filter).

    ``solve_times_s`` (one QP solve each), ``step_times_s`` (its whole work for one env and
    period) and ``estimator_resets``.
    """
    out: dict[str, Any] = {}
    for key in ("solve_times_s", "step_times_s"):
        times = getattr(policy, key, None)
        if isinstance(times, list):
            out[key] = list(times)
    if hasattr(policy, "estimator_resets"):
        out["estimator_resets"] = int(policy.estimator_resets)
    return out


def _merge_timing(parts: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The recorded times of several processes' runs of one policy, as one."""
    out: dict[str, Any] = {}
    for part in parts:
        for key, value in part.items():
            out[key] = out.get(key, 0 if key == "estimator_resets" else []) + value
    return out


def _controller_timing(timing: Mapping[str, Any]) -> dict[str, Any]:
    """Median, p99 and mean [us] of recorded solve and step times (:func:`_timing_of`); empty without any."""
    out: dict[str, Any] = {}
    for key, name in (("solve_times_s", "solve"), ("step_times_s", "step")):
        times = timing.get(key)
        if times:
            us = np.asarray(times) * 1e6
            out[f"{name}_us_median"] = float(np.median(us))
            out[f"{name}_us_p99"] = float(np.percentile(us, 99))
            out[f"{name}_us_mean"] = float(us.mean())
            out["n_solves" if name == "solve" else "n_controller_steps"] = int(us.size)
    if out and "estimator_resets" in timing:
        out["estimator_resets"] = int(timing["estimator_resets"])
    return out


def _check_workers(workers: Any, n_seeds: int) -> int:
    """``workers`` checked (a positive integer), and capped at the number of seeds."""
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got workers={workers!r}")
    return min(int(workers), n_seeds)


def _run_seeds(run: Mapping[str, Any], seeds: Sequence[int], bar: Any) -> dict[str, Any]:
    """Build the policy of ``run`` (:func:`evaluate`'s arguments) and run ``seeds`` in batches, in this process."""
    chunks = _chunks(seeds, run["batch_size"])
    builder = _make_vec(run["scenario"], len(chunks[0]), run["steps"], run["env_kwargs"])
    try:
        pol, label = make_policy(run["policy"], builder, **run["options"])
    except BaseException:
        builder.close()
        raise
    shield = run["shield"]
    if shield is not None:
        from baselines.shield import make_shield

        if getattr(pol, "privileged", False):
            builder.close()
            raise ValueError(f"shield {shield!r}: the policy {label!r} is privileged (a bound); shield a method")
        pol = make_shield(shield, pol, builder)
        label = f"{label}+shield"
    if bar is not None and hasattr(bar, "set_description"):
        bar.set_description(label)  # opens the evaluation's bar once the policy is built
    keep = run["keep"]
    per_seed: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    try:
        with _torch_threads(run["torch_threads"]):
            for i, chunk in enumerate(chunks):
                recs = run_batch(
                    pol,
                    chunk,
                    scenario=run["scenario"],
                    max_steps=run["steps"],
                    env_kwargs=run["env_kwargs"],
                    progress=bar,
                    venv=builder if i == 0 else None,
                )
                per_seed += [{"seed": r["seed"], **episode_metrics(r)} for r in recs]
                if keep is True:
                    records += recs
                elif keep:
                    records += [_copy_record(r) for r in recs if r["seed"] in keep]
    finally:
        builder.close()
    return {
        "label": label,
        "per_seed": per_seed,
        "records": records,
        "interventions": int(getattr(pol, "interventions", 0)),
        "periods": int(getattr(pol, "periods", 0)),
        "timing": _timing_of(pol),
    }


class _LazyBar:
    """A tqdm bar over env-steps, opened at its first use.

    An error before the run (a policy that does not load) so prints no bar above its message.
    """

    def __init__(self, total: int) -> None:
        self.total = total
        self._bar: Any = None

    def _open(self) -> Any:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, unit="step", unit_scale=True, mininterval=0.5)
        return self._bar

    def set_description(self, text: str) -> None:
        self._open().set_description(text)

    def update(self, n: int) -> None:
        self._open().update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.total = self._bar.n
            self._bar.close()


class _QueueProgress:
    """A worker's progress bar: env-step counts put on the parent's queue."""

    def __init__(self, queue: Any) -> None:
        self.queue = queue

    def update(self, n: int) -> None:
        self.queue.put(int(n))


def _worker(run: Mapping[str, Any], seeds: Sequence[int], queue: Any) -> dict[str, Any]:
    """One worker process's share (:func:`_run_in_processes`); its records copied out of the batch buffers."""
    part = _run_seeds(run, seeds, None if queue is None else _QueueProgress(queue))
    part["records"] = [_copy_record(r) for r in part["records"]]
    return part


#: Shares of the seeds per worker process (:func:`_run_in_processes`).
_SHARES_PER_WORKER = 25


def _run_in_processes(run: Mapping[str, Any], seeds: Sequence[int], n_workers: int, bar: Any) -> dict[str, Any]:
    """:func:`_run_seeds` on shares of the seeds in ``n_workers`` spawned processes; results in seed order.

    The seeds are cut into about ``25 * n_workers`` consecutive shares, each run (policy built,
    vector env, batches) by the next free process.
    """
    import multiprocessing as mp
    import pickle
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor, wait

    try:
        pickle.dumps(run["policy"])
    except Exception as exc:
        raise ValueError(
            f"workers={n_workers} sends the policy to other processes, and {_label(run['policy'])!r} cannot be "
            f"pickled ({type(exc).__name__}: {exc}); give it by name or path, or use workers=1"
        ) from None
    ctx = mp.get_context("spawn")
    # shares of a few seeds each, taken by whichever process is free: episodes that end early
    # (terminations) make equal shares unequal work
    size = max(1, -(-len(seeds) // (_SHARES_PER_WORKER * n_workers)))
    shares = [list(range(i, min(i + size, len(seeds)))) for i in range(0, len(seeds), size)]
    with ctx.Manager() as manager, ProcessPoolExecutor(n_workers, mp_context=ctx) as pool:
        q = manager.Queue() if bar is not None else None
        futures = [pool.submit(_worker, run, [seeds[i] for i in share], q) for share in shares]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.5)
            while q is not None:
                try:
                    bar.update(q.get_nowait())
                except queue_mod.Empty:
                    break
        parts = [f.result() for f in futures]
    per_seed: list[Any] = [None] * len(seeds)
    for share, part in zip(shares, parts, strict=True):
        for i, row in zip(share, part["per_seed"], strict=True):
            per_seed[i] = row
    order = {s: k for k, s in enumerate(seeds)}
    records = sorted((r for part in parts for r in part["records"]), key=lambda r: order[r["seed"]])
    if bar is not None:
        bar.set_description(parts[0]["label"])
    return {
        "label": parts[0]["label"],
        "per_seed": per_seed,
        "records": records,
        "interventions": sum(p["interventions"] for p in parts),
        "periods": sum(p["periods"] for p in parts),
        "timing": _merge_timing([p["timing"] for p in parts]),
    }
