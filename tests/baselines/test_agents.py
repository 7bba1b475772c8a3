"""Agents without train/: shipped ones, a user's own SB3 zip, RL Zoo run folders."""

from __future__ import annotations

import collections
import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

import exo_gym
from baselines.agents import PRETRAINED_DIR, load_agent, pretrained_names, read_zoo_yaml, zoo_run
from baselines.cli import main
from baselines.evaluation import evaluate
from baselines.residual import ResidualOnController
from exo_gym.residual import ResidualPolicy

ENV = "exo_gym-ExoKneeEHA-v0"  # rl_zoo3's folder name for exo_gym/ExoKneeEHA-v0


@pytest.fixture(scope="module")
def tiny_zips(tmp_path_factory):
    """A residual PPO (9 observations) and a plain one (8), untrained, as a user would save them."""
    from stable_baselines3 import PPO

    d = tmp_path_factory.mktemp("zips")
    res_env = ResidualOnController(gym.make(exo_gym.ENV_ID), base="blf-ftc", scale=0.02, decision_period=10)
    plain_env = gym.make(exo_gym.ENV_ID)
    out = {}
    for key, env in (("residual", res_env), ("plain", plain_env)):
        model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
        model.save(d / f"{key}.zip")
        out[key] = d / f"{key}.zip"
    return out


def test_pretrained_are_found_next_to_the_package():
    assert PRETRAINED_DIR.name == "pretrained" and PRETRAINED_DIR.parent.name == "train"
    names = pretrained_names()
    assert list(names) == sorted(names)
    assert all((PRETRAINED_DIR / n / "model.zip").is_file() for n in names)


@pytest.mark.skipif("residual-sac-ftc" not in pretrained_names(), reason="not shipped")
def test_a_pretrained_agent_is_a_residual_policy_on_its_base():
    pol = load_agent("residual-sac-ftc", gym.make(exo_gym.ENV_ID))
    assert isinstance(pol, ResidualPolicy)
    assert (pol.scale, pol.decision_period, pol.base.name) == (0.02, 10, "blf-ftc")


def test_own_zip_benchmarks_through_the_documented_cli_path(tiny_zips, tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["benchmark", "--agent", str(tiny_zips["residual"]), "--residual-base", "blf-ftc", "--scale", "0.02"]
    argv += ["--decision-period", "10", "--controllers", "blf-ftc", "--seeds", "1000-1001", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    data = json.loads((out / "benchmark.json").read_text())
    s = data["summary"]["residual"]
    assert s["n_episodes"] == 2 and s["budget"] == "-"
    # an untrained residual of authority 0.02 on blf-ftc stays close to blf-ftc
    assert 0.3 < s["score"] < 3 and s["success_rate"] == 1.0
    assert "| residual |" in (out / "benchmark.md").read_text()
    assert "residual" in capsys.readouterr().out


def test_own_model_through_the_python_api(tiny_zips):
    from stable_baselines3 import PPO

    model = PPO.load(tiny_zips["plain"], device="cpu")
    res = evaluate(model, tier="paper", seeds=[0, 1], max_steps=200, reference=None)
    assert res["n_episodes"] == 2 and res["policy"] == "PPO"
    same = evaluate(str(tiny_zips["plain"]), tier="paper", seeds=[0, 1], max_steps=200, reference=None)
    assert same["per_seed"] == res["per_seed"]
    # a residual zip without its base, or a plain one with a base, is refused with a reason
    with pytest.raises(ValueError, match="residual_base"):
        load_agent(tiny_zips["residual"], gym.make(exo_gym.ENV_ID))
    with pytest.raises(ValueError, match="observes 8"):
        load_agent(tiny_zips["plain"], gym.make(exo_gym.ENV_ID), residual_base="blf-ftc")


def _zoo_folder(root, zip_path, wrapper):
    """``<log>/ppo/<env>_1/`` as rl_zoo3 writes it (yaml.dump of OrderedDicts)."""
    run = root / "ppo" / f"{ENV}_1"
    (run / ENV).mkdir(parents=True)
    (run / f"{ENV}.zip").write_bytes(zip_path.read_bytes())
    config = collections.OrderedDict([("env_kwargs", {"scenario": "random"}), ("env_wrapper", wrapper)])
    config["n_timesteps"] = 1000.0
    (run / ENV / "config.yml").write_text(yaml.dump(config))
    (run / ENV / "args.yml").write_text(yaml.dump(collections.OrderedDict([("algo", "ppo"), ("env", exo_gym.ENV_ID)])))
    return run


def test_zoo_run_folder(tiny_zips, tmp_path):
    wrapper = [{"baselines.residual.ResidualOnController": {"base": "blf", "scale": 0.05, "decision_period": 4}}]
    run = _zoo_folder(tmp_path, tiny_zips["residual"], wrapper)
    assert read_zoo_yaml(run / ENV / "config.yml")["env_wrapper"] == wrapper
    info = zoo_run(run)
    assert info["algo"] == "ppo" and info["model"].name == f"{ENV}.zip" and info["best_model"] is None
    assert zoo_run(run / ENV)["run"] == run  # the params sub-folder points at its run
    pol = load_agent(run, gym.make(exo_gym.ENV_ID))
    assert isinstance(pol, ResidualPolicy)
    assert (pol.scale, pol.decision_period, pol.base.name, pol.name) == (0.05, 4, "blf", f"{ENV}_1")
    with pytest.raises(FileNotFoundError, match="best_model"):
        load_agent(run, gym.make(exo_gym.ENV_ID), best=True)
    res = evaluate(str(run), "random", [1000], max_steps=100, reference=None)
    assert res["policy"] == f"{ENV}_1" and np.isfinite(res["rmse_m"])


def test_zoo_run_with_a_foreign_wrapper_is_refused(tiny_zips, tmp_path):
    run = _zoo_folder(tmp_path, tiny_zips["residual"], ["rl_zoo3.wrappers.TimeFeatureWrapper"])
    with pytest.raises(ValueError, match="unsupported env_wrapper"):
        load_agent(run, gym.make(exo_gym.ENV_ID))


def test_missing_agent_is_a_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_agent(tmp_path / "nope.zip", gym.make(exo_gym.ENV_ID))


@pytest.mark.parametrize(
    ("name", "env_id", "scale"),
    [
        ("residual-sac-realistic", "exo_gym/ExoKneeEHA-Realistic-v0", 0.02),
        ("residual-sac-harsh", "exo_gym/ExoKneeEHA-Harsh-v0", 0.1),
        ("residual-ppo-realistic", "exo_gym/ExoKneeEHA-Realistic-v0", 0.02),
        ("residual-ppo-harsh", "exo_gym/ExoKneeEHA-Harsh-v0", 0.05),
    ],
)
def test_the_tier_agents_are_residuals_on_blf_chain(name, env_id, scale):
    from baselines.agents import pretrained_tier, read_record

    if name not in pretrained_names():
        pytest.skip("not shipped")
    pol = load_agent(name, gym.make(env_id))
    assert isinstance(pol, ResidualPolicy)
    assert (pol.scale, pol.decision_period, pol.base.name) == (scale, 10, "blf-chain")
    rec = read_record(name)
    assert pretrained_tier(name) == env_id.split("-")[1].lower() and rec["timesteps"] > 0 and rec["wall_clock_s"] > 0


def test_residual_options_for_a_run_that_fixes_them_are_refused():
    env = gym.make_vec(exo_gym.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point")
    name = pretrained_names()[0]
    for opts in ({"scale": 5.0}, {"decision_period": 1}, {"residual_base": "none"}):
        with pytest.raises(ValueError, match="bare .zip only"):
            load_agent(name, env, **opts)


def test_a_zip_loaded_as_the_wrong_algorithm_is_a_value_error_naming_algo(tiny_zips):
    env = gym.make_vec(exo_gym.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="algo"):
        load_agent(tiny_zips["plain"], env, algo="sac")


def test_a_plain_recurrent_agent_keeps_its_lstm_state_from_step_to_step(tmp_path):
    from sb3_contrib import RecurrentPPO

    from baselines.agents import RecurrentAgent, detect_algo

    env = gym.make(exo_gym.ENV_ID)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu",
                         policy_kwargs={"lstm_hidden_size": 8, "net_arch": [8]})  # fmt: skip
    model.save(tmp_path / "lstm.zip")
    assert detect_algo(tmp_path / "lstm.zip") == "ppo_lstm"
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    pol = load_agent(tmp_path / "lstm.zip", venv)
    assert isinstance(pol, RecurrentAgent)
    obs, _ = venv.reset(seed=[3, 4])
    state, start = None, np.ones(2, dtype=bool)
    for _ in range(30):  # the reference loop carries the state by hand, as SB3's evaluate_policy does
        want, state = pol.model.predict(obs, state=state, episode_start=start, deterministic=True)
        got, _ = pol.predict(obs, episode_start=start)
        np.testing.assert_array_equal(got, want)
        obs, *_ = venv.step(want)
        start = np.zeros(2, dtype=bool)


def test_two_agents_with_the_same_file_name_are_told_apart_by_path(tiny_zips, tmp_path):
    import shutil

    paths = []
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        paths.append(str(shutil.copy(tiny_zips["plain"], tmp_path / d / "model.zip")))
    out = tmp_path / "bench"
    argv = ["benchmark", "--agent", *paths, "--controllers", "pid", "--seeds", "1000-1000", "--max-steps", "50"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "benchmark.json").read_text())["summary"]
    assert set(summary) == {"pid", "model", paths[1]}
