"""The native vector env and the SB3 VecEnv adapter against the single env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from engine_helpers import single_trajectory, vector_trajectory

import exo_gym
from exo_gym.engine import _COLUMN_OF
from exo_gym.sb3 import ExoKneeSB3VecEnv
from exo_gym.vector import ExoKneeEHAVectorEnv


@pytest.mark.parametrize("n_envs", [3, 300])  # 300 runs the threaded kernel
def test_sub_env_i_seeded_s_matches_single_env_seeded_s(n_envs):
    rng = np.random.default_rng(1)
    steps = 250
    actions = rng.uniform(-1, 1, (steps, n_envs, 1)).astype(np.float32)
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", max_episode_steps=120)
    assert isinstance(venv, ExoKneeEHAVectorEnv)
    vec = vector_trajectory(venv, 40, actions)
    assert vec["term"].sum() > n_envs // 3, "random actions should end several episodes (autoreset exercised)"
    for i in sorted({0, 1, n_envs - 1}):
        single = single_trajectory(40 + i, actions[:, i], max_episode_steps=120)
        for key in vec:
            assert np.array_equal(vec[key][:, i], single[key]), (i, key)


def test_autoreset_next_step_semantics():
    venv = ExoKneeEHAVectorEnv(2, max_episode_steps=5)
    obs0, _ = venv.reset(seed=7)
    a = np.zeros((2, 1), np.float32)
    for _ in range(4):
        _, _, te, tr, _ = venv.step(a)
        assert not tr.any()
    _, _, te, tr, _ = venv.step(a)
    assert tr.all() and not te.any()
    obs, rew, te, tr, info = venv.step(a)  # the reset step: action ignored
    assert np.array_equal(rew, np.zeros(2)) and not te.any() and not tr.any()
    assert np.array_equal(info["t"], np.zeros(2))
    env = gym.make(exo_gym.ENV_ID, max_episode_steps=5)
    env.reset(seed=7)
    assert np.array_equal(env.reset()[0], obs[0]), "second episode of sub-env 0 = second episode of the single env"


def test_seeding_same_and_different():
    a = ExoKneeEHAVectorEnv(4).reset(seed=[1, 2, 3, 4])[0]
    b = ExoKneeEHAVectorEnv(4).reset(seed=[1, 2, 3, 4])[0]
    c = ExoKneeEHAVectorEnv(4).reset(seed=[5, 6, 7, 8])[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[0], a[1])


def test_vector_info_layout_and_spaces():
    venv = ExoKneeEHAVectorEnv(3)
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.shape == (3, 8) and venv.action_space.shape == (3, 1)
    assert venv.observation_space.contains(obs)
    _, _, _, _, info = venv.step(np.zeros((3, 1), np.float32))
    for key in ("t", "y_p", "y_p_ref", "error", "theta", "theta_ref", "u_cmd", "u", "fault_h", "fault_delta", "k_c"):
        assert info[key].shape == (3,)
        assert info["_" + key].dtype == bool and info["_" + key].all()
    assert info["constraint_violated"].dtype == bool


@pytest.mark.parametrize(
    "bad", [np.full((2, 1), np.nan), np.array([[0.0], [np.inf]]), np.zeros((3, 1)), np.zeros((2, 2)), np.zeros(())]
)
def test_vector_rejects_bad_actions(bad):
    venv = ExoKneeEHAVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        venv.step(bad)


def test_vector_rejects_bad_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        ExoKneeEHAVectorEnv(0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        ExoKneeEHAVectorEnv(2, max_episode_steps=0)
    with pytest.raises(ValueError, match="scenario"):
        ExoKneeEHAVectorEnv(2, scenario="nope")
    with pytest.raises(ValueError, match="reset_mask"):
        ExoKneeEHAVectorEnv(2).reset(options={"reset_mask": np.ones(3, bool)})


def test_sb3_vecenv_matches_single_env_with_same_step_reset():
    venv = ExoKneeSB3VecEnv(3, max_episode_steps=100)
    venv.seed(20)
    obs = venv.reset()
    env = gym.make(exo_gym.ENV_ID, max_episode_steps=100)
    sobs, _ = env.reset(seed=21)
    assert np.array_equal(obs[1], sobs)
    rng = np.random.default_rng(3)
    n_done = 0
    for _ in range(300):
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        obs, rew, done, infos = venv.step(a)
        sobs, sr, te, tr, _ = env.step(a[1])
        assert np.float32(sr) == rew[1]
        assert done[1] == (te or tr)
        if te or tr:
            n_done += 1
            assert np.array_equal(infos[1]["terminal_observation"], sobs)
            assert infos[1]["TimeLimit.truncated"] == (tr and not te)
            sobs, _ = env.reset()
        assert np.array_equal(obs[1], sobs)
    assert n_done >= 2


def test_sb3_trains_on_the_native_batch(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    model = PPO("MlpPolicy", VecMonitor(ExoKneeSB3VecEnv(4)), n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(256)
    assert model.num_timesteps >= 256


def test_batched_controller_drives_vector_env():
    from baselines import make_controller

    venv = ExoKneeEHAVectorEnv(8, scenario="paper", max_episode_steps=2000)
    ctrl = make_controller("blf-ftc", venv)
    obs, _ = venv.reset(seed=0)
    worst = 0.0
    for _ in range(2000):
        a, _ = ctrl.predict(obs)
        assert a.shape == (8, 1)
        obs, _, te, tr, info = venv.step(a)
        worst = max(worst, float(np.abs(info["error"]).max()))
        assert not te.any()
    assert worst < venv.k_c


@pytest.mark.parametrize(
    ("scenario", "n", "config"),
    [
        ("paper", 5, {}),
        ("random", 5, {}),
        ("random", 70, {}),  # a whole block of lanes and part of a second
        ("random", 300, {}),  # threaded: the chunks' boundaries fall inside blocks
        ("random", 70, {"n_substeps": 1}),
        ("random", 70, {"n_substeps": 3}),
        ("random", 70, {"exact_sines": True}),
    ],
)
def test_ideal_and_full_loops_agree_bit_for_bit_on_ideal_rows(scenario, n, config):
    """The ideal stepping loop (in passes over lanes of envs) writes what the full loop (one env at a time) writes.

    Every record and info column the same bit for bit, over 400 steps with autoresets and
    with the load sinusoids' reseeds; the lanes are the ideal loop's working memory only.
    """
    from engine_helpers import make_engine, same

    from exo_gym.kernels import InfoColumns, _ideal_env_step_all, _step_all

    loops = (_step_all[True], _step_all[False], _ideal_env_step_all)  # full, lanes, ideal one env at a time
    engines = [make_engine(n, key=9, scenario=scenario, **config) for _ in loops]
    assert not any(e.full for e in engines) and (engines[0].b.state["chain"] == 0.0).all()
    rng = np.random.default_rng(1)
    pending = np.zeros(n, dtype=bool)
    for k in range(400):
        a = rng.uniform(-1, 1, n)
        pending[:] = k % 97 == 96  # some autoresets too
        pending[k % n] |= k % 89 == 88
        cols = [InfoColumns.empty(n) for _ in loops]
        for loop, e, c in zip(loops, engines, cols, strict=True):
            loop(n, pending, e.b, e.templates, e.cfg, a, c)
    full = engines[0]
    for e, c in zip(engines[1:], cols[1:], strict=True):
        for name in full.b._fields:
            if name != "lanes":
                assert same(getattr(full.b, name), getattr(e.b, name)), name
        for name in InfoColumns._fields:
            assert same(getattr(cols[0], name), getattr(c, name)), name


def test_ideal_loop_takes_over_mid_episode_from_the_records():
    """Records the full loop advanced (the load sinusoids mid-rotation) go on in the ideal loop as in the full one.

    The ideal loop keeps the load sinusoids in its lanes from step to step; when the records
    moved on without it (here: 30 steps of the full loop, then the ideal loop, then the full
    loop again), it takes them from the records, and it writes them back at every step.
    """
    from engine_helpers import make_engine, same

    from exo_gym.kernels import InfoColumns, _step_all

    n = 9
    ref, mixed = make_engine(n, key=4, scenario="random"), make_engine(n, key=4, scenario="random")
    rng = np.random.default_rng(2)
    none = np.zeros(n, dtype=bool)
    for k in range(100):
        a = rng.uniform(-1, 1, n)
        _step_all[True](n, none, ref.b, ref.templates, ref.cfg, a, InfoColumns.empty(0))
        _step_all[k < 30 or k >= 70](n, none, mixed.b, mixed.templates, mixed.cfg, a, InfoColumns.empty(0))
        if k in (29, 69, 99):
            for name in ref.b._fields:
                if name != "lanes":
                    assert same(getattr(ref.b, name), getattr(mixed.b, name)), (k, name)


@pytest.mark.parametrize("scenario", ["paper", "random"])
def test_ideal_reset_loop_writes_what_the_full_one_writes(scenario):
    """A configuration without a tier resets through the ideal loop: the same bits as the full reset."""
    from engine_helpers import make_engine, same

    from exo_gym.kernels import _ideal_reset_all, _reset_all

    n = 6
    full, ideal = make_engine(n, key=4, scenario=scenario), make_engine(n, key=4, scenario=scenario)
    mask = np.array([True, False, True, True, False, True])
    for episode in range(3):
        full.b.episodes[mask] += 1
        ideal.b.episodes[mask] += 1
        _reset_all(n, mask, full.b, full.templates, full.cfg)
        _ideal_reset_all(n, mask, ideal.b, ideal.templates, ideal.cfg)
        for name in full.b._fields:
            assert same(getattr(full.b, name), getattr(ideal.b, name)), (episode, name)


@pytest.mark.parametrize("scenario", ["realistic", "harsh-v1"])
def test_chain_loop_agrees_bit_for_bit_with_the_full_loop_on_a_tier(scenario):
    """A tier's stepping loop is the full one without the ideal integrator: same bits, autoresets included."""
    from engine_helpers import make_engine, same

    from exo_gym.kernels import InfoColumns, _chain_step_all, _step_all

    n = 4
    full, chain = make_engine(n, key=21, scenario=scenario), make_engine(n, key=21, scenario=scenario)
    assert full._tier and (full.b.state["chain"] != 0.0).all()
    rng = np.random.default_rng(2)
    pending = np.zeros(n, dtype=bool)
    for k in range(300):
        a = rng.uniform(-1, 1, n)
        pending[:] = k % 71 == 70
        pending[k % n] |= k % 53 == 52
        cols_full, cols_chain = InfoColumns.empty(n), InfoColumns.empty(n)
        _step_all[True](n, pending, full.b, full.templates, full.cfg, a, cols_full)
        _chain_step_all(n, pending, chain.b, chain.templates, chain.cfg, a, cols_chain)
    for name in full.b._fields:
        assert same(getattr(full.b, name), getattr(chain.b, name)), name
    for name in InfoColumns._fields:
        assert same(getattr(cols_full, name), getattr(cols_chain, name)), name


def test_engine_compiles_only_its_configurations_variants():
    """A first env without a tier takes the ideal reset and stepping loops; a tier's env, the chain's loop.

    The single env steps the ideal plant one env at a time; a batch of ``LANES_FROM`` envs or
    more in the loop over lanes of envs.

    Counted in a child process (this checkout's cache, warm after the tests above) by the
    overloads, compiled or loaded, of each loop. The ideal reset loop has no tier draw and
    no sensor model and the chain's loop no ideal integrator, so neither is compiled for a
    configuration that cannot use it.
    """
    import subprocess
    import sys

    code = """
import gymnasium as gym, numpy as np, exo_gym
from exo_gym import kernels as k
loops = (k._reset_rows, k._ideal_reset_rows, k._step_rows, k._ideal_step_rows, k._ideal_env_step_rows, k._chain_step_rows)
env = gym.make(exo_gym.ENV_ID); env.reset(seed=0); env.step(np.zeros(1, np.float32))
print([len(f.overloads) for f in loops])
venv = gym.make_vec("exo_gym/ExoKneeEHA-Realistic-v1", num_envs=2, vectorization_mode="vector_entry_point")
venv.reset(seed=0); venv.step(np.zeros((2, 1), np.float32))
print([len(f.overloads) for f in loops])
venv = gym.make_vec(exo_gym.ENV_ID, num_envs=k.LANES_FROM, vectorization_mode="vector_entry_point")
venv.reset(seed=0); venv.step(np.zeros((k.LANES_FROM, 1), np.float32))
print([len(f.overloads) for f in loops])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[-4:-1] == ["[0, 1, 0, 0, 1, 0]", "[1, 1, 0, 0, 1, 1]", "[1, 1, 0, 1, 1, 1]"], out


@pytest.mark.parametrize("scenario", ["paper", "realistic"])
def test_info_columns_of_the_loop_are_the_transposed_records(scenario):
    """The rows a NEXT_STEP step hands out are the info records, as the main thread would transpose them."""
    venv = ExoKneeEHAVectorEnv(num_envs=300, scenario=scenario, max_episode_steps=40)  # above the threading threshold
    venv.reset(seed=3)
    e = venv._engine
    rng = np.random.default_rng(0)
    for _ in range(90):  # through autoresets
        info = venv.step(rng.uniform(-1, 1, (300, 1)).astype(np.float32))[4]
        assert e._columns is not None
        expected = e._transposed()
        for key, kind, j in _COLUMN_OF:
            want = getattr(expected, kind)[j]
            assert info[key].dtype == want.dtype and np.array_equal(info[key], want), key
    previous = info["u"].copy()
    venv.step(np.zeros((300, 1), dtype=np.float32))
    assert np.array_equal(info["u"], previous), "an info array handed out must not change at the next step"


def test_engine_takes_the_full_loops_once_an_env_is_on_the_chain():
    from exo_gym.params import SensingParams

    venv = ExoKneeEHAVectorEnv(num_envs=2, scenario="paper")
    venv.reset(seed=0)
    assert not venv._engine.full
    venv.reset(seed=0, options={"sensing": SensingParams(position_noise_m=5e-6)})
    assert venv._engine.full and (venv._engine.b.state["chain"] == 1.0).all()
    noisy = venv.step(np.zeros((2, 1), dtype=np.float32))[0]
    venv.reset(seed=0)  # back on the ideal plant: the ideal loops again
    assert not venv._engine.full
    clean = venv.step(np.zeros((2, 1), dtype=np.float32))[0]
    assert not np.array_equal(noisy[:, 0], clean[:, 0]), "the sensing chain must have acted"
    assert ExoKneeEHAVectorEnv(num_envs=2, scenario="realistic")._engine.full


def test_info_masks_are_fresh_arrays_and_do_not_steer_the_next_reset():
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = venv.step(np.zeros((3, 1)))
    info["_t"][:] = False  # a user (or a wrapper) editing a returned mask in place
    _, info = venv.reset(seed=0)
    assert np.array_equal(info["t"], np.zeros(3)) and info["_t"].all()
    _, _, _, _, again = venv.step(np.zeros((3, 1)))
    assert not np.shares_memory(again["_t"], info["_t"])


def test_a_refused_vector_reset_changes_nothing():
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    e = venv.unwrapped._engine
    keys, episodes = e.b.base_keys.copy(), e.b.episodes.copy()
    with pytest.raises(ValueError, match=r"seed\[1\]"):
        venv.reset(seed=[1, -1, 2])
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=-4)
    assert np.array_equal(e.b.base_keys, keys) and np.array_equal(e.b.episodes, episodes)


def test_numpy_integer_seeds_act_as_python_ints():
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    a, _ = venv.reset(seed=np.int64(3))
    b, _ = venv.reset(seed=3)
    assert np.array_equal(a, b)
    assert np.array_equal(venv.reset(seed=[np.int32(5), None])[0][0], venv.reset(seed=[5, None])[0][0])
    env = gym.make(exo_gym.ENV_ID)
    assert np.array_equal(env.reset(seed=np.int64(3))[0], a[0])
    sb3 = ExoKneeSB3VecEnv(2)
    sb3.seed(np.int64(3))
    assert np.array_equal(sb3.reset(), a)


def test_sb3_vecenv_refuses_a_step_before_reset_and_a_subset_env_method():
    from gymnasium.error import ResetNeeded

    venv = ExoKneeSB3VecEnv(2, info_keys=("hit_stop", "sensor_fault_position", "t"))
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((2, 1)))
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((2, 1)))
    assert type(infos[0]["hit_stop"]) is bool and type(infos[0]["sensor_fault_position"]) is int
    assert type(infos[0]["t"]) is float
    with pytest.raises(ValueError, match="indices"):
        venv.env_method("reset", indices=[0])
    k_before = venv._engine.b.episodes.copy()
    assert len(venv.env_method("reset", indices=[0, 1])) == 2
    assert np.array_equal(venv._engine.b.episodes, k_before + 1)  # one reset, not one per index


def test_a_stepped_env_pickles_and_goes_on_identically():
    import pickle

    env = gym.make(exo_gym.ENV_ID)
    env.reset(seed=4)
    env.step(np.zeros(1))
    twin = pickle.loads(pickle.dumps(env))
    a = env.step(np.full(1, 0.3))
    b = twin.step(np.full(1, 0.3))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_step_results_are_fresh_arrays_the_next_step_leaves_alone():
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=4)
    venv.reset(seed=0)
    first = venv.step(np.zeros((3, 1)))
    kept = [np.copy(x) for x in first[:4]]
    for x in first[:4]:  # a user editing the returned arrays in place
        x[...] = 0
    second = venv.step(np.full((3, 1), 0.5))
    for x, y in zip(first[:4], second[:4], strict=True):
        assert not np.shares_memory(x, y)
    assert not np.shares_memory(second[0], venv.unwrapped._engine.b.obs)
    assert not np.array_equal(second[0], kept[0]), "the plant must have moved"
    for _ in range(2):
        *_, trunc, _ = venv.step(np.zeros((3, 1)))
    assert trunc.all(), "the 4th step reaches max_episode_steps = 4"
    obs, reward, term, trunc, _ = venv.step(np.zeros((3, 1)))  # NEXT_STEP: the autoreset step
    assert not term.any() and not trunc.any() and np.array_equal(reward, np.zeros(3))
    assert np.array_equal(venv.unwrapped._engine.b.k, np.zeros(3, dtype=np.int64))


def test_mark_ends_truncates_at_the_horizon_and_ends_terminated_or_truncated_envs():
    from exo_gym.kernels import mark_ends

    k = np.array([0, 3, 4, 5, 9], dtype=np.int64)
    terminated = np.array([True, False, False, True, False])
    truncated, ended = np.ones(5, dtype=bool), np.ones(5, dtype=bool)
    mark_ends(k, 4, terminated, truncated, ended)
    assert truncated.tolist() == [False, False, True, True, True]
    assert ended.tolist() == [True, False, True, True, True]
    mark_ends(k, np.iinfo(np.int64).max, terminated, truncated, ended)  # no horizon
    assert not truncated.any() and ended.tolist() == terminated.tolist()
    venv = gym.make_vec(exo_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=None)
    venv.reset(seed=0)
    assert not venv.step(np.zeros((2, 1)))[3].any()
