"""Training entry point, residual initialisation, warm-up, resume, pretrained agents."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

import exo_gym
from train.agents import PRETRAINED, PRETRAINED_DIR, critic_warmup, load_agent, load_pretrained, zero_init_actor
from train.cli import load_hyperparams, main, parse_args

SHORT = ["--eval-freq", "100", "--eval-episodes", "1", "--checkpoint-freq", "100", "--no-progress"]
FAST = ["-p", "env.max_episode_steps=400", "residual.critic_warmup_steps=100", "residual.critic_warmup_updates=10"]


def _run_dir(tmp_path, algo):
    (run,) = (tmp_path / algo).iterdir()
    return run


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_short_training_run_writes_a_complete_run_folder(tmp_path, algo):
    extra = ["-p", "env.max_episode_steps=400", "n_steps=64", "batch_size=64"] if algo == "ppo" else FAST
    rc = main(
        [
            "--algo",
            algo,
            "--base",
            "blf-ftc",
            "--timesteps",
            "200",
            "--seed",
            "0",
            "--log-dir",
            str(tmp_path),
            *SHORT,
            *extra,
        ]
    )
    assert rc == 0
    run = _run_dir(tmp_path, algo)
    for name in (
        "config.yml",
        "args.yml",
        "command.txt",
        "model.zip",
        "record.json",
        "progress.csv",
        "eval/evaluations.npz",
    ):
        assert (run / name).exists(), name
    assert list(run.glob("events.out.tfevents.*")), "TensorBoard log"
    assert list((run / "checkpoints").glob("rl_model_*_steps.zip"))
    record = json.loads((run / "record.json").read_text())
    assert record["timesteps"] >= 200 and record["wall_clock_s"] > 0
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["algo"] == algo and cfg["base"] == "blf-ftc"
    env = gym.make(exo_gym.ENV_ID, max_episode_steps=50)
    policy = load_agent(run, env)
    obs, _ = env.reset(seed=0)
    a, _ = policy.predict(obs)
    assert a.shape == (1,) and np.isfinite(a).all()


def test_resume_continues_from_the_last_checkpoint(tmp_path):
    args = ["--algo", "sac", "--base", "none", "--seed", "1", "--log-dir", str(tmp_path), "--run-name", "r", *SHORT]
    assert main([*args, "--timesteps", "200", "-p", "env.max_episode_steps=400", "learning_starts=50"]) == 0
    assert main(["--algo", "sac", "--log-dir", str(tmp_path), "--resume", "r", "--timesteps", "300", *SHORT]) == 0
    record = json.loads((tmp_path / "sac" / "r" / "record.json").read_text())
    assert record["timesteps"] >= 300
    assert len((tmp_path / "sac" / "r" / "command.txt").read_text().splitlines()) == 2


def test_same_seed_same_training(tmp_path):
    actions = []
    for k in range(2):
        argv = [
            "--algo",
            "sac",
            "--base",
            "blf-ftc",
            "--timesteps",
            "150",
            "--seed",
            "3",
            "--log-dir",
            str(tmp_path / str(k)),
            *SHORT,
            *FAST,
        ]
        assert main(argv) == 0
        from stable_baselines3 import SAC

        model = SAC.load(_run_dir(tmp_path / str(k), "sac") / "model.zip", device="cpu")
        obs = np.random.default_rng(0).uniform(-1, 1, (16, 9)).astype(np.float32)
        actions.append(model.predict(obs, deterministic=True)[0])
    assert np.array_equal(actions[0], actions[1])


def test_zero_init_actor_gives_zero_residual_and_warmup_trains_only_the_critic():
    import torch as th
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.agents import make_residual_env

    venv = DummyVecEnv([lambda: make_residual_env("blf-ftc", 0.1, 5, {"max_episode_steps": 300})])
    model = SAC("MlpPolicy", venv, seed=0, device="cpu", batch_size=32, learning_starts=0)
    zero_init_actor(model, -2.0)
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 9)).astype(np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], np.zeros((8, 1), np.float32))
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    critic_before = [p.detach().clone() for p in model.critic.parameters()]
    critic_warmup(model, steps=64, updates=20)
    assert model.replay_buffer.size() >= 64
    assert np.allclose(model.replay_buffer.actions[: model.replay_buffer.size()], 0.0)
    assert all(th.equal(a, b) for a, b in zip(actor_before, model.actor.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(critic_before, model.critic.parameters(), strict=True))


def test_hyperparameter_files_and_overrides():
    for algo in ("ppo", "sac", "td3"):
        hp = load_hyperparams(algo)
        assert "policy" in hp and "residual" in hp and "env" in hp
    hp = load_hyperparams("sac", ("residual.scale=0.05", "batch_size=64", "learning_rate=1e-4"))
    assert hp["residual"]["scale"] == 0.05 and hp["batch_size"] == 64
    assert hp["learning_rate"] == 1e-4
    with pytest.raises(ValueError, match="key=value"):
        load_hyperparams("sac", ("oops",))
    with pytest.raises(ValueError, match="not a block"):
        load_hyperparams("sac", ("nope.x=1",))


def test_bad_command_lines():
    with pytest.raises(SystemExit):
        parse_args(["--algo", "dqn"])
    with pytest.raises(SystemExit):
        parse_args(["--base", "nope"])
    with pytest.raises(SystemExit):
        parse_args(["--timesteps", "0"])


@pytest.mark.parametrize("name", PRETRAINED)
def test_pretrained_agent_loads_and_runs_two_seeds(name):
    from baselines.runner import run_episode

    assert (PRETRAINED_DIR / name / "model.zip").exists(), f"{name} is not shipped"
    record = json.loads((PRETRAINED_DIR / name / "record.json").read_text())
    assert record["wall_clock_s"] <= 30 * 60
    env = gym.make(exo_gym.ENV_ID, max_episode_steps=2000)
    policy = load_pretrained(name, env)
    for seed in (1000, 1001):
        rec = run_episode(policy, env, seed=seed)
        assert rec["n_steps"] >= 1 and np.isfinite(rec["error"]).all()


def test_unknown_pretrained_name():
    env = gym.make(exo_gym.ENV_ID)
    with pytest.raises(ValueError, match="available"):
        load_pretrained("nope", env)
