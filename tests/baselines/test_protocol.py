"""The frozen protocol: tiers, seed splits, episode length."""

from __future__ import annotations

import pytest

import exo_gym.scenarios
from baselines import protocol
from baselines.protocol import BENCHMARK_SEEDS, EVAL_SEEDS, TIER_NAMES, available_tiers, get_tier, training_seed


def test_seed_splits_are_disjoint_and_fixed():
    assert BENCHMARK_SEEDS == tuple(range(1000, 1100)) and EVAL_SEEDS == tuple(range(5000, 5010))
    train = {training_seed(s, i) for s in range(3) for i in (0, 1, 999)}
    assert min(train) >= 100_000
    assert not train & set(BENCHMARK_SEEDS) and not train & set(EVAL_SEEDS)
    assert training_seed(0, 0) == 100_000 and training_seed(2, 3) == 102_003
    with pytest.raises(ValueError):
        training_seed(0, 1000)  # would collide with run seed 1


def test_tiers_of_the_installed_scenarios():
    assert TIER_NAMES == ("paper", "random", "realistic", "harsh", "realistic-v1", "harsh-v1", "harsh-v2")
    for name in ("paper", "random"):
        t = get_tier(name)
        assert t.scenario == name and t.episode_steps == 20000 and t.benchmark_seeds == BENCHMARK_SEEDS
    assert set(available_tiers()) == set(TIER_NAMES)


def test_future_tiers_need_their_scenario(monkeypatch):
    if "realistic" not in exo_gym.scenarios.SCENARIOS:
        with pytest.raises(ValueError, match="needs the exo_gym scenario 'realistic'"):
            get_tier("realistic")
    monkeypatch.setattr(exo_gym.scenarios, "SCENARIOS", (*exo_gym.scenarios.SCENARIOS, "realistic", "harsh"))
    assert get_tier("harsh").scenario == "harsh"
    assert protocol.available_tiers() == TIER_NAMES
    with pytest.raises(ValueError, match="unknown tier"):
        get_tier("moon")


def test_a_run_follows_the_protocol_only_on_all_benchmark_seeds_at_full_length():
    from baselines.protocol import BENCHMARK_SEEDS, EPISODE_STEPS, get_tier

    t = get_tier("random")
    assert t.is_protocol(list(BENCHMARK_SEEDS), EPISODE_STEPS)
    assert not t.is_protocol([0], EPISODE_STEPS)  # other seeds
    assert not t.is_protocol([100000], EPISODE_STEPS)  # a training seed
    assert not t.is_protocol(list(BENCHMARK_SEEDS)[:50], EPISODE_STEPS)  # half of them
    assert not t.is_protocol(list(BENCHMARK_SEEDS), EPISODE_STEPS - 1)  # shorter episodes
    assert not t.is_protocol(list(BENCHMARK_SEEDS), EPISODE_STEPS, {"n_substeps": 4})  # another env
