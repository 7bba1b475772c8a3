"""The frozen evaluation protocol: tiers, seed splits and episode length.

A *tier* is a scenario of :mod:`exo_gym.scenarios` with three disjoint seed sets:

* training seeds: ``100000 + 1000 * run_seed + i`` for training sub-env ``i`` of a run
  started with ``--seed run_seed`` (:func:`training_seed`), all >= 100000;
* evaluation seeds for model selection (checkpoint choice, early stopping, tuning): 5000-5009;
* benchmark seeds 1000-1099: reported, never used in training or tuning.

Episodes last :data:`EPISODE_STEPS` control periods (20000 x 0.5 ms = 10 s) unless
terminated. The tiers ``realistic`` and ``harsh`` are usable as soon as
:data:`exo_gym.scenarios.SCENARIOS` has scenarios of those names. Nothing here may change
without a new protocol version (:data:`PROTOCOL_VERSION`): results are only comparable
within one version. The v1 tiers (``realistic-v1``, ``harsh-v1``) are the v0 tiers with
the v1 hydraulic effects (``docs/realism.md``); ``realistic`` and ``harsh`` keep meaning v0;
``harsh-v2`` is ``harsh-v1`` with shorter stuck-valve windows (10-50 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "BENCHMARK_SEEDS",
    "EPISODE_STEPS",
    "PROTOCOL_ENV_KWARGS",
    "EVAL_SEEDS",
    "PROTOCOL_VERSION",
    "TIER_NAMES",
    "TRAIN_SEED_BASE",
    "Tier",
    "available_tiers",
    "get_tier",
    "training_seed",
]

PROTOCOL_VERSION: str = "1"
#: Every tier of the protocol, in order of difficulty.
TIER_NAMES: tuple[str, ...] = ("paper", "random", "realistic", "harsh", "realistic-v1", "harsh-v1", "harsh-v2")
#: Episode length in control periods (10 s at 0.5 ms).
EPISODE_STEPS: int = 20000
#: The env arguments every protocol run steps with: the arithmetic the published tables were
#: made with (every sinusoid and the limb's linkage by ``sin`` and ``cos``; see
#: ``EnvConfig.exact_sines``). The default kernel advances the sinusoids by rotation, which
#: differs by rounding (at most about 1e-10 m); a high-gain controller amplifies that over an
#: episode (``blf-chain`` on realistic-v1: single episodes' RMS error by up to 6 %, the
#: table's aggregate 0.05279 -> 0.05275 mm), so the protocol pins the arithmetic and its
#: numbers stay reproducible bit for bit. Training and the vector env default to the fast kernel.
PROTOCOL_ENV_KWARGS: dict = {"exact_sines": True}
#: Held-out seeds of the benchmark, never used in training or tuning.
BENCHMARK_SEEDS: tuple[int, ...] = tuple(range(1000, 1100))
#: Seeds for model selection (the evaluation callback of training, tuning).
EVAL_SEEDS: tuple[int, ...] = tuple(range(5000, 5010))
#: Training seeds start here.
TRAIN_SEED_BASE: int = 100_000
#: Training sub-envs per run seed (``i`` in :func:`training_seed` must stay below it).
TRAIN_SEEDS_PER_RUN: int = 1000


def training_seed(run_seed: int, i: int = 0) -> int:
    """Scenario seed of training sub-env ``i`` of a run with ``--seed run_seed``."""
    run_seed, i = int(run_seed), int(i)
    if run_seed < 0 or not 0 <= i < TRAIN_SEEDS_PER_RUN:
        raise ValueError(f"need run_seed >= 0 and 0 <= i < {TRAIN_SEEDS_PER_RUN}, got {run_seed}, {i}")
    return TRAIN_SEED_BASE + TRAIN_SEEDS_PER_RUN * run_seed + i


@dataclass(frozen=True)
class Tier:
    """One tier of the protocol.

    Attributes:
        name: tier name (one of :data:`TIER_NAMES`).
        scenario: the exo_gym scenario it runs.
        benchmark_seeds: the reported seeds.
        eval_seeds: model-selection seeds.
        episode_steps: truncation horizon in control periods.
    """

    name: str
    scenario: str
    benchmark_seeds: tuple[int, ...] = BENCHMARK_SEEDS
    eval_seeds: tuple[int, ...] = EVAL_SEEDS
    episode_steps: int = EPISODE_STEPS

    def is_training_seed(self, seed: int) -> bool:
        """True for seeds of the training range (>= :data:`TRAIN_SEED_BASE`)."""
        return int(seed) >= TRAIN_SEED_BASE

    def is_protocol(self, seeds: list[int], steps: int, env_kwargs: dict | None = None) -> bool:
        """Whether a run on ``seeds`` of ``steps`` control periods follows the protocol.

        That is: all of the benchmark seeds, at the protocol's episode length, on the tier's env unchanged.
        """
        return list(seeds) == list(self.benchmark_seeds) and int(steps) == self.episode_steps and not env_kwargs

    def as_dict(self) -> dict:
        """JSON-ready description (written into ``benchmark.json``)."""
        return {
            "protocol_version": PROTOCOL_VERSION,
            "tier": self.name,
            "scenario": self.scenario,
            "benchmark_seeds": f"{self.benchmark_seeds[0]}-{self.benchmark_seeds[-1]}",
            "eval_seeds": f"{self.eval_seeds[0]}-{self.eval_seeds[-1]}",
            "training_seeds": f">= {TRAIN_SEED_BASE} ({TRAIN_SEED_BASE} + {TRAIN_SEEDS_PER_RUN} * run_seed + i)",
            "episode_steps": self.episode_steps,
        }


def _scenarios() -> tuple[str, ...]:
    from exo_gym.scenarios import SCENARIOS

    return tuple(SCENARIOS)


def available_tiers() -> tuple[str, ...]:
    """The tiers whose scenario the installed exo_gym provides."""
    have = _scenarios()
    return tuple(t for t in TIER_NAMES if t in have)


def get_tier(name: str) -> Tier:
    """The tier ``name``.

    Raises:
        ValueError: for a name outside :data:`TIER_NAMES`, or a tier whose scenario the
            installed exo_gym does not have yet.
    """
    if name not in TIER_NAMES:
        raise ValueError(f"unknown tier {name!r}; the protocol's tiers are {', '.join(TIER_NAMES)}")
    if name not in _scenarios():
        raise ValueError(
            f"tier {name!r} needs the exo_gym scenario {name!r}, which this exo_gym does not have "
            f"(available tiers: {', '.join(available_tiers())})"
        )
    return Tier(name=name, scenario=name)


assert not set(BENCHMARK_SEEDS) & set(EVAL_SEEDS)
assert max(BENCHMARK_SEEDS + EVAL_SEEDS) < TRAIN_SEED_BASE
