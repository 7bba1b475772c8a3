"""Train a residual agent: ``python -m train --algo sac --base blf-ftc --timesteps N --seed S``.

Hyperparameters come from ``train/hyperparams/{algo}.yml`` (the entry for
``exo_gym/ExoKneeEHA-v0``, else ``default``), overridden by ``-p key=value`` (dotted
keys reach nested blocks: ``-p residual.scale=0.05``). Each run folder
``logs/{algo}/{run}/`` keeps ``config.yml`` (the resolved hyperparameters),
``args.yml``, ``command.txt``, TensorBoard logs (``tb/``), ``progress.csv``,
checkpoints (with the replay buffer for off-policy algorithms), ``eval/evaluations.npz``,
``best/best_model.zip``, ``model.zip`` and ``record.json`` (timesteps, wall clock).
Observations are already normalised by the env, so no VecNormalize statistics are used.
Ctrl-C saves ``model.zip``; ``--resume RUN`` continues from RUN's last checkpoint.
"""

from __future__ import annotations

import argparse
import ast
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

import exo_gym
from train.agents import (
    ALGOS,
    BASES,
    EVAL_SEEDS,
    FixedSeeds,
    critic_warmup,
    make_base,
    make_residual_env,
    training_seed,
    zero_init_actor,
)

__all__ = ["Args", "main", "run"]

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"


@dataclass(frozen=True)
class Args:
    """Command-line arguments of a training run."""

    algo: str = "sac"
    """One of ppo, sac, td3."""
    base: str = "blf-ftc"
    """Base controller: blf-ftc-paper, blf-ftc or none (the agent acts alone)."""
    timesteps: int = 100_000
    """Agent steps to train for (each lasts ``decision_period`` control ticks)."""
    seed: int = 0
    """Seed of the algorithm and of the training scenarios (see train.agents)."""
    n_envs: int | None = None
    """Parallel training envs (default: the hyperparameter file's, else 1). >1 uses the native batch."""
    log_dir: str = "logs"
    """Where run folders go."""
    run_name: str | None = None
    """Run folder name (default: {base}_s{seed}_{timestamp})."""
    resume: str | None = None
    """Continue run RUN (a folder name under log_dir/algo) from its last checkpoint."""
    params: tuple[str, ...] = field(default_factory=tuple)
    """Hyperparameter overrides key=value (YAML values, dotted keys for nested blocks)."""
    eval_freq: int = 20_000
    """Agent steps between evaluations on the held-out seeds 5000-5009."""
    eval_episodes: int = 5
    """Episodes per evaluation (full 10 s episodes)."""
    checkpoint_freq: int = 50_000
    """Agent steps between checkpoints."""
    progress_bar: bool = True
    """Show SB3's progress bar."""
    verbose: int = 0
    """SB3 verbosity."""


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse the command line into :class:`Args`."""
    p = argparse.ArgumentParser(prog="python -m train", description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=sorted(ALGOS), default="sac")
    p.add_argument("--base", choices=BASES, default="blf-ftc")
    p.add_argument("--timesteps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--log-dir", default="logs")
    p.add_argument("--run-name", default=None)
    p.add_argument("--resume", metavar="RUN", default=None)
    p.add_argument("-p", "--params", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--eval-freq", type=int, default=20_000)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--checkpoint-freq", type=int, default=50_000)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", type=int, default=0)
    a = p.parse_args(argv)
    for name in ("timesteps", "eval_freq", "eval_episodes", "checkpoint_freq"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if a.n_envs is not None and a.n_envs < 1:
        p.error("--n-envs must be >= 1")
    return Args(
        algo=a.algo,
        base=a.base,
        timesteps=a.timesteps,
        seed=a.seed,
        n_envs=a.n_envs,
        log_dir=a.log_dir,
        run_name=a.run_name,
        resume=a.resume,
        params=tuple(a.params),
        eval_freq=a.eval_freq,
        eval_episodes=a.eval_episodes,
        checkpoint_freq=a.checkpoint_freq,
        progress_bar=not a.no_progress,
        verbose=a.verbose,
    )


def load_hyperparams(algo: str, overrides: tuple[str, ...] = ()) -> dict[str, Any]:
    """The YAML entry for the env ID (else ``default``) with ``key=value`` overrides applied."""
    data = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    hp = dict(data.get(exo_gym.ENV_ID, data["default"]))
    hp["residual"] = dict(hp.get("residual", {}))
    hp["env"] = dict(hp.get("env", {}))
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"hyperparameter override {item!r} must look like key=value")
        key, value = item.split("=", 1)
        node = hp
        *parents, leaf = key.split(".")
        for k in parents:
            if not isinstance(node.get(k), dict):
                raise ValueError(f"hyperparameter override {item!r}: {k!r} is not a block of {algo}.yml")
            node = node[k]
        node[leaf] = _yaml_value(value)
    return hp


def _yaml_value(text: str) -> Any:
    """A YAML scalar, reading exponent floats such as ``1e-4`` as numbers (YAML 1.1 reads a string)."""
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _policy_kwargs(text: str | dict | None) -> dict[str, Any]:
    if text is None:
        return {}
    if isinstance(text, dict):
        return text
    tree = ast.parse(text, mode="eval").body
    if not (isinstance(tree, ast.Call) and getattr(tree.func, "id", None) == "dict"):
        raise ValueError(f"policy_kwargs must be a dict(...) expression, got {text!r}")
    return {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}


def _latest_checkpoint(run_dir: Path) -> Path | None:
    ckpts = sorted(run_dir.glob("checkpoints/rl_model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[-2]))
    return ckpts[-1] if ckpts else None


def build_envs(cfg: dict[str, Any], n_envs: int, seed: int):
    """Training VecEnv (seeded with the training seeds) and the evaluation VecEnv."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    res, env_kw, base = cfg["residual"], cfg["env"], cfg["base"]
    if n_envs == 1:
        venv = DummyVecEnv([lambda: Monitor(make_residual_env(base, res["scale"], res["decision_period"], env_kw))])
    else:
        from exo_gym.sb3 import ExoKneeResidualSB3VecEnv

        kw = dict(env_kw)
        venv = VecMonitor(
            ExoKneeResidualSB3VecEnv(
                n_envs,
                base_factory=None if base == "none" else (lambda e: make_base(base, e)),
                scale=res["scale"],
                decision_period=res["decision_period"],
                max_episode_steps=kw.pop("max_episode_steps", 20000),
                **kw,
            )
        )
    venv.seed(training_seed(seed))
    eval_kw = {**env_kw, "max_episode_steps": 20000}
    if n_envs == 1:
        eval_env = DummyVecEnv(
            [
                lambda: Monitor(
                    FixedSeeds(make_residual_env(base, res["scale"], res["decision_period"], eval_kw), EVAL_SEEDS)
                )
            ]
        )
    else:  # the same wrapper type as the training env, as EvalCallback expects
        eval_env = VecMonitor(
            DummyVecEnv(
                [lambda: FixedSeeds(make_residual_env(base, res["scale"], res["decision_period"], eval_kw), EVAL_SEEDS)]
            )
        )
    return venv, eval_env


def run(args: Args) -> Path:
    """Train as ``args`` says; return the run folder."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.noise import NormalActionNoise

    algo_cls = getattr(sb3, ALGOS[args.algo])
    root = Path(args.log_dir) / args.algo
    if args.resume:
        run_dir = root / args.resume
        if not (run_dir / "config.yml").exists():
            raise FileNotFoundError(f"--resume {args.resume}: {run_dir / 'config.yml'} not found")
        cfg = yaml.safe_load((run_dir / "config.yml").read_text())
    else:
        hp = load_hyperparams(args.algo, args.params)
        cfg = {"algo": args.algo, "base": args.base, "env_id": exo_gym.ENV_ID, **hp}
        if args.base == "none":  # the agent acts alone: full authority, plain initialisation
            cfg["residual"] = {**cfg["residual"], "scale": 1.0, "zero_init_actor": False}
            cfg["residual"].pop("critic_warmup_steps", None)
            cfg["residual"].pop("initial_log_std", None)
        cfg["n_envs"] = int(args.n_envs or cfg.get("n_envs", 1))
        name = args.run_name or f"{args.base}_s{args.seed}_{time.strftime('%Y%m%d-%H%M%S')}"
        run_dir = root / name
        run_dir.mkdir(parents=True, exist_ok=False)
        (run_dir / "config.yml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        (run_dir / "args.yml").write_text(
            yaml.safe_dump({**asdict(args), "params": list(args.params)}, sort_keys=False)
        )
    with open(run_dir / "command.txt", "a") as fh:
        fh.write(" ".join(shlex.quote(a) for a in [sys.executable, "-m", "train", *sys.argv[1:]]) + "\n")

    n_envs = int(cfg["n_envs"])
    venv, eval_env = build_envs(cfg, n_envs, args.seed)
    res = cfg["residual"]
    kwargs = {
        k: v
        for k, v in cfg.items()
        if k not in {"algo", "base", "env_id", "residual", "env", "n_envs", "policy", "action_noise_std"}
    }
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"))
    if cfg.get("action_noise_std"):
        kwargs["action_noise"] = NormalActionNoise(mean=[0.0], sigma=[float(cfg["action_noise_std"])])
    logger = configure(str(run_dir), ["csv", "tensorboard"] + (["stdout"] if args.verbose else []))

    t_start = time.time()
    warm: dict[str, float] = {}
    if args.resume:
        ckpt = _latest_checkpoint(run_dir)
        if ckpt is None:
            raise FileNotFoundError(f"--resume {args.resume}: no checkpoint in {run_dir / 'checkpoints'}")
        model = algo_cls.load(ckpt, env=venv, device="cpu")
        buf = ckpt.with_name(ckpt.name.replace("rl_model_", "rl_model_replay_buffer_").replace(".zip", ".pkl"))
        if buf.exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buf)
        print(f"resuming {run_dir} from {ckpt.name} at {model.num_timesteps} steps", flush=True)
    else:
        model = algo_cls(cfg["policy"], venv, seed=args.seed, device="cpu", verbose=args.verbose, **kwargs)
        if res.get("zero_init_actor"):
            zero_init_actor(model, res.get("initial_log_std"))
    model.set_logger(logger)
    if not args.resume and res.get("critic_warmup_steps") and hasattr(model, "replay_buffer"):
        print(f"critic warm-up: {res['critic_warmup_steps']} base-controller steps, "
              f"{res.get('critic_warmup_updates', 0)} critic updates", flush=True)  # fmt: skip
        warm = critic_warmup(model, int(res["critic_warmup_steps"]), int(res.get("critic_warmup_updates", 0)))
        model.learning_starts = 0

    callbacks = [
        EvalCallback(
            eval_env,
            n_eval_episodes=args.eval_episodes,
            eval_freq=max(args.eval_freq // n_envs, 1),
            log_path=str(run_dir / "eval"),
            best_model_save_path=str(run_dir / "best"),
            deterministic=True,
            verbose=args.verbose,
        ),
        CheckpointCallback(
            save_freq=max(args.checkpoint_freq // n_envs, 1),
            save_path=str(run_dir / "checkpoints"),
            save_replay_buffer=hasattr(model, "replay_buffer"),
        ),
    ]
    remaining = args.timesteps - (model.num_timesteps if args.resume else 0)
    interrupted = False
    try:
        if remaining > 0:
            model.learn(
                remaining, callback=callbacks, progress_bar=args.progress_bar, reset_num_timesteps=not args.resume
            )
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: saving the model", flush=True)
    finally:
        model.save(run_dir / "model.zip")
        record = {
            "algo": cfg["algo"],
            "base": cfg["base"],
            "timesteps": int(model.num_timesteps),
            "control_ticks": int(model.num_timesteps) * int(res["decision_period"]),
            "critic_warmup_steps": int(res.get("critic_warmup_steps") or 0) if not args.resume else 0,
            "wall_clock_s": round(time.time() - t_start, 1),
            "n_envs": n_envs,
            "seed": args.seed,
            "interrupted": interrupted,
            **warm,
        }
        prev = run_dir / "record.json"
        if args.resume and prev.exists():
            old = json.loads(prev.read_text())
            record["wall_clock_s"] = round(record["wall_clock_s"] + old.get("wall_clock_s", 0.0), 1)
        prev.write_text(json.dumps(record, indent=2))
    print(f"run folder: {run_dir}  ({record['timesteps']} steps, {record['wall_clock_s']} s)", flush=True)
    return run_dir


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    try:
        run(parse_args(argv))
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
