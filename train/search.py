"""Optuna search spaces of the residual agents, and fault-tolerant RDB storage, for the zoo's ``-optimize``.

Importing this module (``--gym-packages exo_gym train.search``, which ``python -m
train`` adds) does two things inside RL Baselines3 Zoo, whose own hooks are a per-algorithm
sampler table and a storage string:

* it replaces the zoo's samplers (and converters, for ``--trial-id``) of sac, tqc,
  crossq, ppo and ppo_lstm by the residual search spaces below: small learning rates,
  short horizons and small networks, around the hand-tuned recipes of ``hyperparams/``;
  the residual wrapper (base, scale, decision period) and the callbacks stay as in the
  YAML file;
* an RDB URL given to ``--storage`` (``sqlite:///...``, ``postgresql://...``,
  ``mysql://...``) becomes an ``optuna.storages.RDBStorage`` with a heartbeat
  (``EXO_GYM_HEARTBEAT`` seconds, default 60) and ``RetryHeartbeatStaleTrialCallback``:
  a trial whose worker died is marked FAIL by the next worker that starts a trial, and
  re-queued once with the same parameters. Journal files (``*.log``) stay as the zoo
  makes them (optuna 5.1's journal storage has no heartbeat).

Three repairs of the zoo (``rl_zoo3.exp_manager``), installed on import:

* a sampled (or ``--trial-id``-loaded) ``policy_kwargs`` updates the YAML's instead of
  replacing it, so that what the search does not sample (``lstm_hidden_size`` of
  ``ppo_lstm``, ``n_critics``/``n_quantiles`` of ``tqc``) stays the recipe's;
* ``--trial-id 0`` loads trial 0 (the zoo tests the id for truth and so ignored it);
* a PPO / RecurrentPPO trial is evaluated after whole rollouts only
  (:class:`RolloutTrialEvalCallback`): a small budget such as ``-n 100`` gives one
  evaluation after the first rollout instead of dozens within it.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
from rl_zoo3 import exp_manager, hyperparams_opt
from rl_zoo3.callbacks import TrialEvalCallback
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from train import native

__all__ = [
    "RolloutTrialEvalCallback",
    "convert",
    "heartbeat_storage",
    "merge_policy_kwargs",
    "sample_offpolicy",
    "sample_onpolicy",
]


def convert(params: dict[str, Any]) -> dict[str, Any]:
    """Sampled parameters -> model keyword arguments (network width, log-std, gradient steps)."""
    kw = dict(params)
    policy_kwargs: dict[str, Any] = {"net_arch": [kw.pop("net_width")] * 2}
    if "log_std_init" in kw:
        policy_kwargs["log_std_init"] = kw.pop("log_std_init")
    if "train_freq" in kw:
        kw["gradient_steps"] = kw["train_freq"]
    return {**kw, "policy_kwargs": policy_kwargs}


def merge_policy_kwargs(recipe: Any, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` with its ``policy_kwargs`` laid over the recipe's (a dict or the YAML's ``"dict(...)"`` string)."""
    if "policy_kwargs" not in params or not recipe:
        return params
    if isinstance(recipe, str):  # the zoo's YAML form, evaluated as the zoo does
        recipe = eval(recipe, {"dict": dict})  # noqa: S307 - the project's own YAML files
    return {**params, "policy_kwargs": {**recipe, **params["policy_kwargs"]}}


def sample_offpolicy(trial: optuna.Trial, n_actions: int = 1, n_envs: int = 1, additional_args: Any = None, algo: str = "sac") -> dict[str, Any]:  # fmt: skip
    """Residual SAC / TQC / CrossQ: learning rate, discount, batch, Polyak rate (not CrossQ), update ratio, width."""
    p: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "train_freq": trial.suggest_categorical("train_freq", [1, 2, 4]),
        "net_width": trial.suggest_categorical("net_width", [64, 128, 256]),
    }
    if algo != "crossq":
        p["tau"] = trial.suggest_categorical("tau", [0.005, 0.01, 0.02, 0.05])
    return convert(p)


def sample_onpolicy(trial: optuna.Trial, n_actions: int = 1, n_envs: int = 1, additional_args: Any = None) -> dict[str, Any]:  # fmt: skip
    """Residual PPO / RecurrentPPO: rollout length, minibatch, epochs, discount, GAE, clip, lr, initial log-std, width."""
    n_steps = trial.suggest_categorical("n_steps", [256, 512, 1024, 2048])
    batch_size = trial.suggest_categorical("batch_size", [64, 128, 256])
    return convert(
        {
            "n_steps": n_steps,
            "batch_size": min(batch_size, n_steps * n_envs),
            "n_epochs": trial.suggest_categorical("n_epochs", [5, 10]),
            "gamma": trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99]),
            "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
            "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
            "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
            "log_std_init": trial.suggest_categorical("log_std_init", [-3.0, -2.0, -1.0]),
            "net_width": trial.suggest_categorical("net_width", [64, 128, 256]),
        }
    )


def heartbeat_storage(storage: Any) -> Any:
    """An RDB URL as a heartbeat-enabled ``RDBStorage`` (SQLite: folder created, 60-s lock timeout); else unchanged."""
    if not isinstance(storage, str) or storage.endswith(".log"):
        return storage
    engine_kwargs = None
    if storage.startswith("sqlite:///"):
        Path(storage.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        engine_kwargs = {"connect_args": {"timeout": 60}}
    interval = int(os.environ.get("EXO_GYM_HEARTBEAT", "60"))
    with warnings.catch_warnings():  # heartbeat and its retry callback are "experimental" since optuna 2.8
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            storage,
            engine_kwargs=engine_kwargs,
            heartbeat_interval=interval,
            grace_period=2 * interval,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1),
        )


for _algo in ("sac", "tqc", "crossq"):
    hyperparams_opt.HYPERPARAMS_SAMPLER[_algo] = lambda t, a, n, x, _algo=_algo: sample_offpolicy(t, a, n, x, _algo)
for _algo in ("ppo", "ppo_lstm", "ppo_lag"):
    hyperparams_opt.HYPERPARAMS_SAMPLER[_algo] = sample_onpolicy
for _algo in ("sac", "tqc", "crossq", "ppo", "ppo_lstm", "ppo_lag"):
    hyperparams_opt.HYPERPARAMS_CONVERTER[_algo] = convert

if not getattr(optuna.create_study, "_exo_gym", False):
    _create_study = optuna.create_study

    def _create_study_with_heartbeat(*args: Any, storage: Any = None, **kwargs: Any) -> optuna.Study:
        # Workers started together on a new SQLite file race to create its tables and the
        # study (one sees "table already exists" or a duplicated study): retry a few times.
        for attempt in range(5):
            try:
                return _create_study(*args, storage=heartbeat_storage(storage), **kwargs)
            except Exception as exc:  # sqlalchemy's errors or optuna's DuplicatedStudyError
                if attempt == 4 or not kwargs.get("load_if_exists", False) or not _transient(exc):
                    raise
                warnings.warn(f"creating the study failed ({type(exc).__name__}: {exc}); retrying", stacklevel=2)
                time.sleep(0.5 + attempt)
        raise AssertionError("unreachable")

    _create_study_with_heartbeat._exo_gym = True  # type: ignore[attr-defined]
    optuna.create_study = _create_study_with_heartbeat


def _transient(exc: BaseException) -> bool:
    """Whether creating a study may succeed when tried again (a race between workers, a locked file)."""
    import sqlalchemy.exc

    return isinstance(
        exc, (sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError, optuna.exceptions.DuplicatedStudyError)
    )


class RolloutTrialEvalCallback(TrialEvalCallback):
    """The zoo's ``TrialEvalCallback``, evaluating an on-policy model after whole rollouts only.

    The zoo evaluates a trial every ``n_timesteps // n_evaluations // n_envs`` steps per
    env. With a small budget (``-n 100``) that falls far below one PPO rollout
    (``n_steps`` = 256-2048 steps per env, which PPO always completes), so one trial ran
    dozens of 10-episode evaluations of a policy that does not change within a rollout.
    Here the interval is rounded up to a whole number of rollouts (at least one), and a
    line says so when it changes.
    """

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.eval_freq > 0 and isinstance(self.model, OnPolicyAlgorithm):
            n_steps = int(self.model.n_steps)
            freq = max(1, -(-self.eval_freq // n_steps)) * n_steps
            if freq != self.eval_freq:
                print(
                    f"Evaluating the trial every {freq} steps per env (whole rollouts of n_steps={n_steps}) "
                    f"instead of every {self.eval_freq}"
                )
                self.eval_freq = freq


exp_manager.TrialEvalCallback = RolloutTrialEvalCallback  # the name ExperimentManager.objective builds

native.install()  # training envs as the native batched VecEnv (train/native.py)

if not getattr(ExperimentManager.objective, "_exo_gym", False):
    _objective = ExperimentManager.objective
    _read_hyperparameters = ExperimentManager.read_hyperparameters

    def _objective_keeping_recipe(self: Any, trial: optuna.Trial) -> float:
        sampler = hyperparams_opt.HYPERPARAMS_SAMPLER[self.algo]
        recipe = self._hyperparams.get("policy_kwargs")
        hyperparams_opt.HYPERPARAMS_SAMPLER[self.algo] = lambda *a, **k: merge_policy_kwargs(recipe, sampler(*a, **k))
        try:
            return _objective(self, trial)
        finally:
            hyperparams_opt.HYPERPARAMS_SAMPLER[self.algo] = sampler

    def _read_hyperparameters_with_trial(self: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        trial_id, self.trial_id = self.trial_id, None  # the zoo's own loading skips trial 0; do it here
        try:
            hyperparams, saved = _read_hyperparameters(self)
        finally:
            self.trial_id = trial_id
        if self.storage and self.study_name and trial_id is not None:
            print(f"Loading trial {trial_id} from Optuna study {self.study_name}...")
            params = merge_policy_kwargs(
                hyperparams.get("policy_kwargs"), self.load_trial(self.storage, self.study_name, trial_id)
            )
            params.update(self.custom_hyperparams or {})  # -params still wins
            hyperparams.update(params)
            saved.update(params)
        return hyperparams, saved

    _objective_keeping_recipe._exo_gym = True  # type: ignore[attr-defined]
    ExperimentManager.objective = _objective_keeping_recipe  # type: ignore[method-assign]
    ExperimentManager.read_hyperparameters = _read_hyperparameters_with_trial  # type: ignore[method-assign]
