"""Training through RL Baselines3 Zoo: shipped YAML files, callbacks, the ``python -m train`` alias, pretrained agents."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from zoo_helpers import HAS_ZOO  # noqa: E402

if not HAS_ZOO:
    pytest.skip("needs the [train] extra", allow_module_level=True)

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv
from zoo_helpers import ENV_ID, ENV_NAME, FAST_EVAL, HYPERPARAMS, ROOT, shipped_entry, tiny_conf, zoo_algos

from baselines.residual import ResidualOnController
from train.__main__ import main, zoo_argv
from train.callbacks import ProtocolSeeds, ResidualInit, critic_warmup, zero_init_actor

ALGOS_SHIPPED = ("sac", "tqc", "crossq", "ppo", "ppo_lstm")
PRETRAINED = ROOT / "train" / "pretrained"


def _venv(n=1, steps=300):
    return DummyVecEnv([lambda: ResidualOnController(gym.make(ENV_ID, max_episode_steps=steps), "blf-ftc", 0.1, 5)] * n)


def _model(algo, **kw):
    defaults = {"n_steps": 16, "batch_size": 16} if algo.startswith("ppo") else {"batch_size": 32, "learning_starts": 0}
    policy = "MlpLstmPolicy" if algo == "ppo_lstm" else "MlpPolicy"
    return zoo_algos()[algo](policy, _venv(), seed=0, device="cpu", **{**defaults, **kw})


@pytest.mark.parametrize("algo", ["sac", "tqc", "crossq", "td3", "ppo", "ppo_lstm"])
def test_zero_init_actor_gives_a_zero_residual(algo):
    model = _model(algo)
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 9)).astype(np.float32)
    kw = {"episode_start": np.ones(8, bool)} if algo == "ppo_lstm" else {}
    assert not np.allclose(model.predict(obs, deterministic=True, **kw)[0], 0.0)
    zero_init_actor(model, -3.0)
    assert np.array_equal(model.predict(obs, deterministic=True, **kw)[0], np.zeros((8, 1), np.float32))


@pytest.mark.parametrize("algo", ["sac", "tqc", "crossq"])
def test_critic_warmup_trains_the_critic_and_leaves_the_actor(algo):
    model = _model(algo)
    model.set_logger(configure(None, []))
    zero_init_actor(model, -3.0)
    model._last_obs = model.get_env().reset()
    actor = [p.detach().clone() for p in model.actor.parameters()]
    critic = [p.detach().clone() for p in model.critic.parameters()]
    ent = model.log_ent_coef.detach().clone()
    mean_reward = critic_warmup(model, steps=64, updates=20)
    assert 0.5 < mean_reward <= 1.0  # blf-ftc alone tracks well
    assert model.replay_buffer.size() == 64 and np.all(model.replay_buffer.actions[:64] == 0.0)
    assert all(th.equal(a, b) for a, b in zip(actor, model.actor.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True))
    assert th.equal(ent, model.log_ent_coef) and model.learning_starts == 0


def test_residual_init_leaves_a_trained_model_alone():
    model = _model("sac")
    model._n_updates = 5  # as after loading a trained agent (zoo -i)
    before = model.actor.mu.weight.detach().clone()
    cb = ResidualInit(initial_log_std=-3.0, warmup_steps=10, warmup_updates=2)
    cb.init_callback(model)
    cb.on_training_start({}, {})
    assert th.equal(before, model.actor.mu.weight) and model.replay_buffer.size() == 0
    with pytest.raises(ValueError, match=">= 0"):
        ResidualInit(warmup_steps=-1)
    with pytest.raises(ValueError, match="1000-1099"):
        ProtocolSeeds(eval_seeds=[1000])


def test_shipped_yaml_files_are_zoo_entries_with_the_residual_wrapper_and_callbacks():
    for algo in ALGOS_SHIPPED:
        data = yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text())
        for key, hp in data.items():
            assert key == "default" or key.startswith("exo_gym/"), key
            assert "n_timesteps" in hp and "policy" in hp and "env_kwargs" in hp
            (wrapper,) = hp["env_wrapper"]
            assert set(wrapper) == {"baselines.residual.ResidualOnController"}
            names = [next(iter(c)) if isinstance(c, dict) else c for c in hp["callback"]]
            assert names == ["train.callbacks.ResidualInit", "train.callbacks.ProtocolSeeds"]
    assert "exo_gym/ExoKneeEHA-Harsh-v0" in yaml.safe_load((HYPERPARAMS / "ppo_lstm.yml").read_text())
    # sac.yml is the recipe of the shipped residual-sac-ftc
    sac = shipped_entry("sac")
    shipped = yaml.load((PRETRAINED / "residual-sac-ftc" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    for key in ("learning_rate", "gamma", "batch_size", "tau", "n_timesteps", "env_wrapper", "callback", "env_kwargs"):
        assert sac[key] == shipped[key], key


def test_alias_forwards_to_the_zoo_with_defaults_a_later_flag_wins():
    argv = zoo_argv(["--algo", "ppo", "-n", "10"])
    assert argv[:2] == ["--algo", "ppo"] and argv[-2:] == ["-n", "10"]
    assert "train.search" in argv and str(HYPERPARAMS / "ppo.yml") in argv and "--storage" not in argv
    opt = zoo_argv(["-optimize", "-f", "runs"])
    assert opt[opt.index("--storage") + 1] == "sqlite:///runs/sac/optuna.db"


# tqc and crossq share sac's off-policy path through the zoo; their smoke runs (about 25 s) run with -m slow
@pytest.mark.parametrize(
    "algo", [pytest.param(a, marks=pytest.mark.slow) if a in ("tqc", "crossq") else a for a in ALGOS_SHIPPED]
)
def test_zoo_smoke_run_of_each_shipped_recipe(tmp_path, algo, monkeypatch):
    monkeypatch.chdir(tmp_path)
    conf = tiny_conf(tmp_path, algo)
    assert main(["--algo", algo, "-n", "256", "-conf", str(conf), "-f", "logs", "--eval-freq", "128", *FAST_EVAL]) == 0
    run = tmp_path / "logs" / algo / f"{ENV_NAME}_1"
    for name in (f"{ENV_NAME}.zip", "best_model.zip", "evaluations.npz", "native.monitor.csv"):
        assert (run / name).exists(), name
    cfg = yaml.load((run / ENV_NAME / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert cfg["env_wrapper"][0]["baselines.residual.ResidualOnController"]["base"] == "blf-ftc"
    assert np.load(run / "evaluations.npz")["results"].shape[1] == 10  # one episode per seed 5000-5009
    model = zoo_algos()[algo].load(run / f"{ENV_NAME}.zip", device="cpu")
    assert model.observation_space.shape == (9,) and model.num_timesteps >= 256


def test_evaluation_uses_the_protocol_seeds_every_time(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    conf = tiny_conf(tmp_path, "sac")
    assert main(["--algo", "sac", "-n", "300", "-conf", str(conf), "--eval-freq", "100", *FAST_EVAL]) == 0
    res = np.load(tmp_path / "logs" / "sac" / f"{ENV_NAME}_1" / "evaluations.npz")["results"]
    assert res.shape == (3, 10)
    # episodes of 100 ticks on blf-ftc with a residual of authority 0.02: near-identical across evaluations,
    # different across seeds
    assert np.allclose(res[0], res[1], atol=0.5) and np.ptp(res[0]) > 0.01


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "td3"], "td3.yml"),
        (["--seed", "7"], "--seed >= 100000"),
        (["--seed", "7", "--vec-env", "dummy"], "--seed >= 100000"),
        (["--env", "exo_gym/NoSuch-v0"], "not found in gym registry"),
        (["--vec-env", "gpu"], "--vec-env 'gpu'"),
    ],
)
def test_bad_input_is_one_line_status_2_and_no_run_folder(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    conf = ["-conf", str(tiny_conf(tmp_path, "sac"))] if args[0] != "--algo" else []
    assert main([*conf, "-n", "50", "--num-threads", "1", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
    assert not [p for p in (tmp_path / "logs").rglob("*") if p.is_dir() and p.name.startswith("exo_gym")]


@pytest.mark.parametrize("name", ["residual-sac-paper", "residual-ppo-paper", "residual-sac-ftc", "sac-scratch"])
def test_pretrained_agents_in_zoo_format_run_in_their_zoo_env(name):
    d = PRETRAINED / name
    cfg = yaml.load((d / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    args = yaml.load((d / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    ((cls, kw),) = cfg["env_wrapper"][0].items()
    assert cls == "baselines.residual.ResidualOnController"
    env = ResidualOnController(gym.make(args["env"], max_episode_steps=200), **kw)
    model = zoo_algos()[args["algo"]].load(d / "model.zip", device="cpu")
    assert model.observation_space.shape == env.observation_space.shape
    obs, _ = env.reset(seed=5000)
    for _ in range(20):
        obs, r, term, trunc, info = env.step(model.predict(obs, deterministic=True)[0])
        assert np.isfinite(info["error"]) and not term
    assert (d / "record.json").exists() and (d / "legacy_config.yml").exists()


def test_equals_forms_are_read_as_the_split_forms():
    argv = zoo_argv(["--algo=tqc", "-optimize", "--log-folder=runs", "--env=exo_gym/ExoKneeEHA-Harsh-v0"])
    assert str(HYPERPARAMS / "tqc.yml") in argv and "--algo=tqc" not in argv
    assert argv[argv.index("--storage") + 1] == "sqlite:///runs/tqc/optuna.db"
    assert argv[argv.index("--study-name") + 1] == "tqc-exo_gym-ExoKneeEHA-Harsh-v0"


def test_env_kwargs_change_the_training_envs_only():
    argv = zoo_argv(["--env-kwargs", "max_episode_steps:2000", "scenario:'harsh'", "-n", "10"])
    i = argv.index("--eval-env-kwargs")
    assert argv[i + 1 :] == ["scenario:'harsh'", "max_episode_steps:20000"]  # the protocol's 10-s evaluation
    explicit = zoo_argv(["--env-kwargs", "max_episode_steps:2000", "--eval-env-kwargs", "max_episode_steps:100"])
    assert explicit.count("--eval-env-kwargs") == 1 and explicit[-1] == "max_episode_steps:100"
    assert "--eval-env-kwargs" not in zoo_argv(["-n", "10"])


def test_a_failed_run_removes_only_its_own_folder_and_keeps_saved_models(tmp_path):
    from train.__main__ import _RunFolder

    own, other = tmp_path / "sac" / f"{ENV_NAME}_2", tmp_path / "sac" / f"{ENV_NAME}_1"
    for d in (own, other):
        d.mkdir(parents=True)
    _RunFolder.path = own
    assert _RunFolder.discard_if_unused() == "" and not own.exists() and other.exists()
    own.mkdir()
    (own / "rl_model_200_steps.zip").write_bytes(b"")
    assert "kept" in _RunFolder.discard_if_unused() and (own / "rl_model_200_steps.zip").exists()


def test_an_unknown_algo_is_one_line(capsys):
    assert main(["--algo", "foo"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown --algo 'foo'") and "\n" not in err


def test_trial_id_0_loads_trial_0_and_a_search_keeps_the_recipes_other_policy_kwargs(tmp_path, monkeypatch):
    import optuna

    import train.search as search

    merged = search.merge_policy_kwargs(
        "dict(net_arch=[64, 64], lstm_hidden_size=64)", {"policy_kwargs": {"net_arch": [128] * 2}}
    )
    assert merged["policy_kwargs"] == {"net_arch": [128, 128], "lstm_hidden_size": 64}
    monkeypatch.chdir(tmp_path)
    storage = f"sqlite:///{tmp_path}/study.db"
    study = optuna.create_study(storage=storage, study_name="s", direction="maximize")
    params = {"learning_rate": 3.3e-4, "gamma": 0.95, "batch_size": 64, "train_freq": 2, "net_width": 64, "tau": 0.02}
    distributions = {
        "learning_rate": optuna.distributions.FloatDistribution(1e-5, 1e-3, log=True),
        "gamma": optuna.distributions.CategoricalDistribution([0.9, 0.95, 0.98, 0.99]),
        "batch_size": optuna.distributions.CategoricalDistribution([64, 128, 256, 512]),
        "train_freq": optuna.distributions.CategoricalDistribution([1, 2, 4]),
        "net_width": optuna.distributions.CategoricalDistribution([64, 128, 256]),
        "tau": optuna.distributions.CategoricalDistribution([0.005, 0.01, 0.02, 0.05]),
    }
    study.add_trial(optuna.trial.create_trial(params=params, distributions=distributions, value=0.0))
    conf = tiny_conf(tmp_path, "sac", policy_kwargs="dict(net_arch=[32, 32], log_std_init=-3.0)")
    argv = ["--algo", "sac", "-conf", str(conf), "-n", "64", "--eval-freq", "-1", "--storage", storage]
    assert main([*argv, "--study-name", "s", "--trial-id", "0", "--num-threads", "1", "--seed", "100000"]) == 0
    cfg = yaml.load(
        (tmp_path / "logs" / "sac" / f"{ENV_NAME}_1" / ENV_NAME / "config.yml").read_text(), Loader=yaml.UnsafeLoader
    )
    assert cfg["learning_rate"] == 3.3e-4 and cfg["tau"] == 0.02 and cfg["gradient_steps"] == 2
    pk = cfg["policy_kwargs"]
    assert pk["net_arch"] == [64, 64] and pk["log_std_init"] == -3.0  # the sampled width, the recipe's log-std


def test_a_storage_url_that_cannot_work_fails_at_once_without_retries(recwarn):
    import time

    import optuna

    import train.search  # noqa: F401 - installs the retrying create_study

    t0 = time.perf_counter()
    with pytest.raises(Exception):  # noqa: B017 - whatever sqlalchemy raises for a bad URL
        optuna.create_study(storage="foo://bar", study_name="s", load_if_exists=True)
    assert time.perf_counter() - t0 < 1.0 and not [w for w in recwarn if "retrying" in str(w.message)]


@pytest.mark.parametrize("budget", ["-5", "0", "ten"])
def test_a_budget_below_one_step_is_refused(tmp_path, monkeypatch, capsys, budget):
    monkeypatch.chdir(tmp_path)
    assert main(["-n", budget, "--num-threads", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: -n {budget}: the training budget must be a positive integer") and "\n" not in err
    assert not (tmp_path / "logs").exists()


def test_ctrl_c_during_set_up_is_one_line_status_130_and_no_run_folder(tmp_path, monkeypatch, capsys):
    from rl_zoo3.exp_manager import ExperimentManager

    create_envs = ExperimentManager.create_envs

    def interrupted(self, n_envs, eval_env=False, no_log=False):
        if eval_env:  # right after "Creating test environment"
            raise KeyboardInterrupt
        return create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)

    monkeypatch.setattr(ExperimentManager, "create_envs", interrupted)
    monkeypatch.chdir(tmp_path)
    conf = tiny_conf(tmp_path, "sac")
    assert main(["-conf", str(conf), "-n", "50", "--eval-freq", "10", *FAST_EVAL]) == 130
    err = capsys.readouterr().err.strip()
    assert err == "interrupted before training started: no model saved"
    assert not (tmp_path / "logs").exists()  # neither the run folder nor the empty logs/sac it was made in


def test_a_failed_run_leaves_no_empty_algo_folder_but_keeps_one_that_was_there(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["-conf", str(tiny_conf(tmp_path, "sac")), "-n", "50", "--num-threads", "1", "--seed", "7"]
    assert main(argv) == 2 and "--seed >= 100000" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()
    (tmp_path / "logs" / "sac").mkdir(parents=True)
    assert main(argv) == 2
    assert (tmp_path / "logs" / "sac").is_dir() and not list((tmp_path / "logs" / "sac").iterdir())


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("notes.txt", "lr 1e-3\n", "expected a YAML file (.yml or .yaml)"),
        ("string.yml", "just a string\n", "holds str 'just a string'; expected a YAML file"),
        ("list.yml", "- 1\n- 2\n", "holds list"),
        ("entry.yml", "default: 5\n", "the entry 'default' is int 5, expected a mapping of hyperparameters"),
        ("broken.yml", "a: [1,\n", "is not valid YAML"),
        ("missing.yml", None, "no such file"),
        ("no_such_module", None, "no such file or module"),
    ],
)
def test_a_bad_conf_names_the_file_and_what_was_expected(tmp_path, monkeypatch, capsys, name, content, message):
    monkeypatch.chdir(tmp_path)
    if content is not None:
        (tmp_path / name).write_text(content)
    assert main(["-conf", name, "-n", "50"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: -conf {name}") and message in err and "\n" not in err


@pytest.mark.parametrize("storage", ["sqlite:////nonexistent_exo_gym/dir/x.db", "/nonexistent_exo_gym/dir/x.log"])
def test_a_storage_in_a_folder_that_does_not_exist_is_refused(tmp_path, monkeypatch, capsys, storage):
    monkeypatch.chdir(tmp_path)
    assert main(["-optimize", "--storage", storage, "-n", "50", "--n-trials", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: --storage {storage}: the folder /nonexistent_exo_gym/dir does not exist; create it first"
    assert not Path("/nonexistent_exo_gym").exists() and not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-p", "nosuch=1"], "argument -params: malformed 'nosuch=1': expected key:value"),  # -p: -params
        (["-params", "learning_rate:1e-3", "gamma:"], "argument -params: malformed 'gamma:': expected key:value"),
        (["--env-kwargs", "scenario:harsh"], "argument --env-kwargs: cannot evaluate the value of 'scenario:harsh'"),
    ],
)
def test_a_malformed_key_value_names_the_argument_and_the_form(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    assert main(["-conf", str(tiny_conf(tmp_path, "sac")), "-n", "50", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "SyntaxError: invalid syntax (<string>, line 0)" not in err
    assert not (tmp_path / "logs").exists()


def test_the_critic_warm_up_says_that_it_runs(capsys):
    model = _model("sac", verbose=1)
    model.set_logger(configure(None, []))
    model._last_obs = model.get_env().reset()
    cb = ResidualInit(initial_log_std=-3.0, warmup_steps=20, warmup_updates=2)
    cb.init_callback(model)
    cb.on_training_start({}, {})
    out = capsys.readouterr().out
    assert "critic warm-up, 20 base-controller steps then 2 critic updates" in out and "warm-up done in" in out
    assert model.replay_buffer.size() == 20


@pytest.mark.parametrize("algo", ["ppo", pytest.param("sac", marks=pytest.mark.slow)])  # sac: about 35 s
def test_native_training_envs_train_the_same_model_as_dummyvecenv(tmp_path, monkeypatch, capsys, algo):
    """The native batched VecEnv gives the zoo the same transitions: equal seeds, equal weights."""
    from train.native import ENV_VAR

    monkeypatch.setenv(ENV_VAR, "native")  # main() sets it; restored after the test
    monkeypatch.chdir(tmp_path)
    conf = tiny_conf(tmp_path, algo, env_kwargs={"max_episode_steps": 60})  # episodes end within the run
    argv = ["--algo", algo, "-n", "400", "-conf", str(conf), "--eval-freq", "-1", *FAST_EVAL]
    assert main([*argv, "-f", "native"]) == 0
    assert "Training envs: exo-gym's native ExoKneeResidualSB3VecEnv" in capsys.readouterr().out
    assert main([*argv, "-f", "dummy", "--vec-env", "dummy"]) == 0
    assert "Training envs: the zoo's DummyVecEnv (EXO_GYM_VEC_ENV=dummy)" in capsys.readouterr().out
    runs = {k: tmp_path / k / algo / f"{ENV_NAME}_1" for k in ("native", "dummy")}
    assert (runs["native"] / "native.monitor.csv").exists() and (runs["dummy"] / "0.monitor.csv").exists()
    models = {k: zoo_algos()[algo].load(r / f"{ENV_NAME}.zip", device="cpu") for k, r in runs.items()}
    a, b = (m.policy.state_dict() for m in models.values())
    assert models["native"].num_timesteps == models["dummy"].num_timesteps >= 400
    assert all(th.equal(a[k], b[k]) for k in a)


def test_native_training_envs_only_where_they_give_the_same_transitions():
    from train.native import native_residual_args

    ok = [{"baselines.residual.ResidualOnController": {"base": "pid", "scale": 0.1}}]
    assert native_residual_args("exo_gym/ExoKneeEHA-Harsh-v1", ok) == ({"base": "pid", "scale": 0.1}, "")
    assert native_residual_args("Pendulum-v1", ok)[0] is None
    assert "not exactly one" in native_residual_args(ENV_ID, [*ok, "gymnasium.wrappers.ClipAction"])[1]
    assert "not exactly one" in native_residual_args(ENV_ID, None)[1]
    assert "ClipAction" in native_residual_args(ENV_ID, ["gymnasium.wrappers.ClipAction"])[1]
