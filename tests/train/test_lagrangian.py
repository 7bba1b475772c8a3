"""PPO-Lagrangian: the PID multiplier, the penalised reward, and a zoo run of ppo_lag."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from zoo_helpers import ENV_NAME, FAST_EVAL, HAS_ZOO, tiny_conf  # noqa: E402

if not HAS_ZOO:
    pytest.skip("needs the [train] extra", allow_module_level=True)

import numpy as np

from baselines.controllers import make_controller
from exo_gym.sb3 import ExoKneeResidualSB3VecEnv
from train.lagrangian import CostPenalty, PPOLagrangian, pid_update


def test_the_multiplier_rises_while_the_cost_exceeds_the_budget_and_falls_when_it_does_not():
    lam, integral, prev, seen = 0.0, 0.0, None, []
    for cost in [0.5] * 5 + [0.0] * 30:
        lam, integral = pid_update(cost, 0.2, integral, prev, kp=1.0, ki=0.5, kd=0.0)
        prev = cost
        seen.append(lam)
    up, down = np.diff(seen[:5]), np.diff(seen[5:])
    assert (up > 0).all() and seen[0] == pytest.approx(0.3 + 0.5 * 0.3)  # Kp*delta + Ki*I by hand
    # below budget: I = 1.5 - 0.2 k after k rollouts at zero cost, lam = max(0, -0.2 + 0.5 I) by hand
    assert (down <= 0).all() and seen[9] == pytest.approx(0.05) and seen[10:] == [0.0] * 25
    with pytest.raises(ValueError, match="finite"):
        pid_update(float("nan"), 0.01, 0.0, None, 1.0, 0.5, 0.0)


def test_the_derivative_term_acts_on_rising_cost_only():
    assert pid_update(0.3, 0.0, 0.0, 0.1, 0.0, 0.0, 2.0)[0] == pytest.approx(0.4)
    assert pid_update(0.1, 0.0, 0.0, 0.3, 0.0, 0.0, 2.0)[0] == 0.0


def _venv(n=4):
    return ExoKneeResidualSB3VecEnv(
        n, base_factory=lambda e: make_controller("pid", e), scale=0.5, decision_period=5,
        scenario="harsh", max_episode_steps=400,
    )  # fmt: skip


def test_the_penalised_reward_is_the_scaled_lagrangian_of_each_step():
    venv = _venv()
    venv.seed(100000)
    pen = CostPenalty(_venv())
    pen.seed(100000)
    venv.reset(), pen.reset()
    pen.lam = 3.0
    rng = np.random.default_rng(0)
    costs = []
    for _ in range(40):
        a = rng.uniform(-1, 1, (4, 1)).astype(np.float32)
        _, r, _, infos = venv.step(a)
        _, rp, _, _ = pen.step(a)
        c = np.array([i["mean_cost"] for i in infos])
        costs.append(c)
        np.testing.assert_allclose(rp, (r - 3.0 * c) / 4.0, rtol=1e-6)
    assert 0 < np.mean(costs) < 1  # the harsh tier under full-scale residuals violates sometimes
    assert pen.take_cost_rate() == pytest.approx(np.mean(costs)) and np.isnan(pen.take_cost_rate())


@pytest.mark.parametrize(("budget", "rises"), [(0.0, True), (1.0, False)])
def test_ppo_lagrangian_raises_its_multiplier_only_over_budget(budget, rises):
    model = PPOLagrangian("MlpPolicy", _venv(), n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu",
                          cost_budget=budget, lagrangian_kp=1.0, lagrangian_ki=0.5)  # fmt: skip
    lams = []
    for _ in range(3):
        model.learn(256, reset_num_timesteps=False)
        lams.append(model.lagrangian_multiplier)
    if rises:
        assert lams[0] > 0 and lams[-1] > lams[0]
    else:
        assert lams == [0.0, 0.0, 0.0]


def test_a_bad_budget_names_the_argument():
    with pytest.raises(ValueError, match="cost_budget"):
        PPOLagrangian("MlpPolicy", _venv(1), cost_budget=-0.1)


def test_ppo_lag_trains_through_the_zoo_and_loads_as_ppo(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    from baselines.agents import load_sb3_model
    from train.__main__ import main

    monkeypatch.chdir(tmp_path)
    conf = tiny_conf(tmp_path, "ppo", cost_budget=0.0)
    assert (
        main(["--algo", "ppo_lag", "-n", "256", "-conf", str(conf), "-f", "logs", "--eval-freq", "-1", *FAST_EVAL]) == 0
    )
    run = tmp_path / "logs" / "ppo_lag" / f"{ENV_NAME}_1"
    assert "cost_budget" in (run / ENV_NAME / "config.yml").read_text()
    model = load_sb3_model(run / f"{ENV_NAME}.zip", "ppo_lag")
    assert isinstance(model, PPO) and model.lagrangian_multiplier >= 0 and model.cost_budget == 0.0
