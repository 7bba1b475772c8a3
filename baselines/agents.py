"""Trained agents as batched policies: the shipped ones, a user's SB3 zip, RL Zoo run folders.

Nothing here imports :mod:`train` (dependencies point exo_gym <- baselines <- train).

* **Pretrained** agents live in ``train/pretrained/<name>/`` (``model.zip``,
  ``config.yml`` with ``algo``, ``base`` and ``residual: {scale, decision_period}``,
  ``record.json`` with the training budget); the folder is found relative to the
  installed packages (:data:`PRETRAINED_DIR`).
* A **user's SB3 zip**: the algorithm is read from the zip (or given); a residual agent
  needs its base, scale and decision period (``residual_base=...``).
* An **RL Baselines3 Zoo run folder** ``<log>/<algo>/<env_name>_<n>/`` with
  ``<env_name>.zip`` (last model) or ``best_model.zip`` and ``<env_name>/config.yml`` /
  ``args.yml``; a residual agent is recognised by its ``env_wrapper``
  ``baselines.residual.ResidualOnController`` and that wrapper's kwargs.

:func:`load_agent` returns an :class:`exo_gym.residual.ResidualPolicy` for residual
agents (the one residual path, shared with training) and the SB3 model itself otherwise.
"""

from __future__ import annotations

import inspect
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "PRETRAINED_DIR",
    "RESIDUAL_WRAPPER",
    "load_agent",
    "load_sb3_model",
    "pretrained_names",
    "pretrained_tier",
    "read_record",
    "read_zoo_yaml",
    "training_budget",
    "zoo_run",
]

#: Where the shipped agents live: ``train/pretrained`` next to the installed ``baselines``.
PRETRAINED_DIR: Path = Path(__file__).resolve().parents[1] / "train" / "pretrained"
#: The zoo ``env_wrapper`` entry that marks a residual agent.
RESIDUAL_WRAPPER = "baselines.residual.ResidualOnController"

_ALGOS = {"ppo": "PPO", "ppo_lag": "PPO", "sac": "SAC", "td3": "TD3", "a2c": "A2C", "ddpg": "DDPG", "dqn": "DQN"}
_CONTRIB = {"tqc": "TQC", "trpo": "TRPO", "ars": "ARS", "crossq": "CrossQ", "ppo_lstm": "RecurrentPPO"}


# -- pretrained ------------------------------------------------------------------------------------
def pretrained_names(root: Path | None = None) -> tuple[str, ...]:
    """Names of the shipped agents (folders of ``root`` with ``model.zip`` and ``config.yml``), sorted."""
    root = PRETRAINED_DIR if root is None else Path(root)
    if not root.is_dir():
        return ()
    return tuple(sorted(p.name for p in root.iterdir() if (p / "model.zip").is_file() and (p / "config.yml").is_file()))


def read_record(name: str, root: Path | None = None) -> dict[str, Any]:
    """``record.json`` of a shipped agent (budget, wall clock, selection)."""
    root = PRETRAINED_DIR if root is None else Path(root)
    return json.loads((root / name / "record.json").read_text())


def pretrained_tier(name: str, root: Path | None = None) -> str:
    """The protocol tier a shipped agent was trained on: ``record.json``'s ``tier``.

    Agents whose record has no ``tier`` were trained on the ``random`` scenario (all
    agents shipped before the realistic and harsh tiers).
    """
    try:
        tier = read_record(name, root).get("tier")
    except (OSError, ValueError, AttributeError):
        tier = None
    return str(tier) if tier else "random"


def training_budget(name: str) -> str:
    """``"150,000 steps, 14.0 min"`` for a shipped agent, ``"-"`` when unknown."""
    try:
        rec = read_record(name)
        return f"{int(rec['timesteps']):,} steps, {float(rec['wall_clock_s']) / 60:.1f} min"
    except (OSError, KeyError, TypeError, ValueError):
        return "-"


# -- RL Zoo ----------------------------------------------------------------------------------------
class _ZooLoader(yaml.SafeLoader):
    """Safe YAML, plus the ``OrderedDict`` tag rl_zoo3 writes for ``config.yml``/``args.yml``."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    pairs = loader.construct_sequence(node, deep=True)
    if len(pairs) == 1 and isinstance(pairs[0], list) and all(isinstance(p, list) and len(p) == 2 for p in pairs[0]):
        pairs = pairs[0]
    return {k: v for k, v in pairs}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)


def read_zoo_yaml(path: str | Path) -> dict[str, Any]:
    """A zoo ``config.yml`` or ``args.yml`` as a dict (a list of [key, value] pairs or a mapping)."""
    data = yaml.load(Path(path).read_text(), Loader=_ZooLoader)  # noqa: S506 - a SafeLoader subclass
    if isinstance(data, list) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in data):
        data = {k: v for k, v in data}
    if not isinstance(data, Mapping):
        raise ValueError(f"{path}: expected a mapping or a list of [key, value] pairs")
    return dict(data)


def zoo_run(path: str | Path) -> dict[str, Any] | None:
    """Describe an RL Zoo run folder (``<log>/<algo>/<env_name>_<n>``), or None if ``path`` is not one.

    Returns ``{"run", "env_name", "algo", "config", "args", "model", "best_model"}``; a
    path to the run's ``<env_name>`` sub-folder is accepted too.
    """
    p = Path(path)
    if p.is_dir() and (p / "config.yml").is_file() and (p.parent / f"{p.name}.zip").exists():
        p = p.parent
    if not p.is_dir():
        return None
    for sub in sorted(q for q in p.iterdir() if q.is_dir() and (q / "config.yml").is_file()):
        last, best = p / f"{sub.name}.zip", p / "best_model.zip"
        if not (last.is_file() or best.is_file()):
            continue
        config = read_zoo_yaml(sub / "config.yml")
        args = read_zoo_yaml(sub / "args.yml") if (sub / "args.yml").is_file() else {}
        return {
            "run": p,
            "env_name": sub.name,
            "algo": str(args.get("algo") or p.parent.name).lower(),
            "config": config,
            "args": args,
            "model": last if last.is_file() else None,
            "best_model": best if best.is_file() else None,
        }
    return None


def _residual_defaults() -> dict[str, Any]:
    from baselines.residual import ResidualOnController

    params = inspect.signature(ResidualOnController.__init__).parameters
    return {k: params[k].default for k in ("base", "scale", "decision_period")}


def zoo_residual(config: Mapping[str, Any]) -> dict[str, Any] | None:
    """``{"base", "scale", "decision_period"}`` of a zoo config's residual wrapper, or None.

    Raises:
        ValueError: for wrappers or settings the evaluation cannot reproduce (any other
            ``env_wrapper``, ``normalize``, ``frame_stack``).
    """
    for key in ("normalize", "frame_stack"):
        if config.get(key):
            raise ValueError(f"the zoo config sets {key}={config[key]!r}, which the evaluation does not reproduce")
    wrappers = config.get("env_wrapper")
    if wrappers is None:
        return None
    if not isinstance(wrappers, list):
        wrappers = [wrappers]
    found = None
    for w in wrappers:
        name, kwargs = next(iter(w.items())) if isinstance(w, Mapping) else (w, {})
        if name != RESIDUAL_WRAPPER:
            raise ValueError(f"unsupported env_wrapper {name!r} in the zoo config (only {RESIDUAL_WRAPPER})")
        found = {**_residual_defaults(), **(kwargs or {})}
    return found


# -- SB3 models ------------------------------------------------------------------------------------
def _algo_class(algo: str) -> Any:
    key = algo.lower()
    if key in _ALGOS:
        import stable_baselines3 as sb3

        return getattr(sb3, _ALGOS[key])
    if key in _CONTRIB:
        import sb3_contrib

        return getattr(sb3_contrib, _CONTRIB[key])
    raise ValueError(f"unknown algorithm {algo!r}; known: {', '.join([*_ALGOS, *_CONTRIB])}")


def _zip_data(path: Path) -> dict[str, Any]:
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip ({exc})") from None


def detect_algo(path: str | Path) -> str:
    """The algorithm of an SB3 zip, from its saved policy class and hyperparameters."""
    data = _zip_data(Path(path))
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for key in ("sac", "td3", "dqn", "ddpg"):
        if f"stable_baselines3.{key}." in module:
            return key
    for key in _CONTRIB:
        if f"sb3_contrib.{key}." in module:
            return key
    if module.startswith("sb3_contrib.common.recurrent"):
        return "ppo_lstm"
    if module.startswith("stable_baselines3.common"):
        if "cg_max_steps" in data:  # sb3-contrib's TRPO keeps SB3's actor-critic policy
            return "trpo"
        return "ppo" if "clip_range" in data else "a2c"
    raise ValueError(f"cannot tell the algorithm of {path} (policy module {module!r}); pass algo= (--algo)")


def _obs_dim(path: Path) -> int | None:
    shape = _zip_data(path).get("observation_space", {}).get("_shape")
    try:
        dims = json.loads(shape) if isinstance(shape, str) else shape
        return int(dims[0]) if dims and len(dims) == 1 else None
    except (TypeError, ValueError, IndexError):
        return None


def load_sb3_model(path: str | Path, algo: str | None = None) -> Any:
    """Load an SB3 model zip on the CPU (``algo`` read from the zip when not given)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no model file {p}")
    key = algo or detect_algo(p)
    cls = _algo_class(key)
    try:
        return cls.load(p, device="cpu")
    except (TypeError, AttributeError, KeyError, ValueError) as exc:  # e.g. a SAC zip loaded as PPO
        raise ValueError(
            f"cannot load {p} as {cls.__name__} ({type(exc).__name__}: {exc}); is algo={key!r} (--algo) right?"
        ) from None


# -- the one entry point ---------------------------------------------------------------------------
def _residual_policy(model: Any, env: Any, base: str, scale: float, decision_period: int, name: str) -> Any:
    from baselines.residual import make_base
    from exo_gym.residual import ResidualPolicy

    return ResidualPolicy(model, make_base(base, env), scale, decision_period, name=name)


def load_agent(
    source: str | Path,
    env: Any,
    *,
    residual_base: str | None = None,
    scale: float | None = None,
    decision_period: int | None = None,
    algo: str | None = None,
    best: bool = False,
    name: str | None = None,
) -> Any:
    """A trained agent as a batched policy for ``env`` (any exo_gym env: single or vector).

    Args:
        source: a shipped agent's name (:func:`pretrained_names`), a run folder with
            ``config.yml`` + ``model.zip`` (``python -m train``), an RL Zoo run folder, or
            an SB3 ``.zip``.
        env: the env the base controller is built from.
        residual_base: for a bare zip: the base controller name (``"none"``: residual
            structure without a base); None means a plain SB3 policy on the env's observation.
        scale: residual authority of a bare residual zip (default 1).
        decision_period: control ticks per agent decision of a bare residual zip (default 1).
        algo: the SB3 algorithm (default: read from the zip or the run's ``args.yml``).
        best: load ``best_model.zip`` of a zoo run instead of the last model.
        name: label for tables (default: the folder or file name).

    Raises:
        FileNotFoundError: if ``source`` names nothing.
        ValueError: for inconsistent residual settings or unsupported zoo settings.
    """
    text = str(source)
    path = Path(source)
    if text in pretrained_names():
        path = PRETRAINED_DIR / text
    given = {"residual_base": residual_base, "scale": scale, "decision_period": decision_period}
    if path.is_dir() and any(v is not None for v in given.values()):
        set_ = ", ".join(k for k, v in given.items() if v is not None)
        raise ValueError(
            f"{set_} (--residual-base/--scale/--decision-period) apply to a bare .zip only; "
            f"{text!r} is a run whose config fixes them"
        )
    if path.is_dir() and (path / "config.yml").is_file() and (path / "model.zip").is_file():
        return _load_flat_folder(path, env, algo, name or path.name)
    if path.is_dir():
        run = zoo_run(path)
        if run is None:
            raise FileNotFoundError(f"{path} is neither a training run folder nor an RL Zoo run folder")
        file = run["best_model"] if best else run["model"]
        if file is None:
            raise FileNotFoundError(f"{run['run']} has no {'best_model.zip' if best else run['env_name'] + '.zip'}")
        model = load_sb3_model(file, algo or run["algo"])
        res = zoo_residual(run["config"])
        label = name or run["run"].name
        if res is None:
            return _plain(model, label)
        return _residual_policy(model, env, res["base"], res["scale"], res["decision_period"], label)
    if not path.is_file():
        raise FileNotFoundError(
            f"no agent {text!r}: not a file, a run folder or a shipped agent ({', '.join(pretrained_names())})"
        )
    dim = _obs_dim(path)
    model = load_sb3_model(path, algo)
    label = name or path.stem
    if residual_base is None:
        if scale is not None or decision_period is not None:
            raise ValueError("scale and decision_period need residual_base (the base controller's name)")
        if dim == 9:
            raise ValueError(
                f"{path} observes 9 values (the observation plus a base action): a residual agent; pass residual_base"
            )
        return _plain(model, label)
    if dim is not None and dim != 9:
        raise ValueError(f"{path} observes {dim} values; a residual agent observes 9 (observation + base action)")
    return _residual_policy(
        model,
        env,
        residual_base,
        1.0 if scale is None else scale,
        1 if decision_period is None else decision_period,
        label,
    )


def _load_flat_folder(path: Path, env: Any, algo: str | None, label: str) -> Any:
    """A folder with ``model.zip`` and ``config.yml``: the shipped layout.

    ``config.yml`` is either the zoo's (``env_wrapper`` naming the residual wrapper;
    ``algo`` in ``args.yml``) or the pre-zoo ``python -m train`` format (``algo``, ``base``,
    ``residual: {scale, decision_period}``).
    """
    cfg = read_zoo_yaml(path / "config.yml")
    args = read_zoo_yaml(path / "args.yml") if (path / "args.yml").is_file() else {}
    if "residual" in cfg and "base" in cfg:
        res = {"base": cfg["base"], **cfg["residual"]}
    else:
        res = zoo_residual(cfg)
    model = load_sb3_model(path / "model.zip", algo or cfg.get("algo") or args.get("algo"))
    if res is None:
        return _plain(model, label)
    return _residual_policy(model, env, res["base"], res["scale"], res["decision_period"], label)


class RecurrentAgent:
    """A plain recurrent SB3 agent (sb3-contrib's ``RecurrentPPO``) as a batched policy.

    Carries one LSTM state per env from call to call (``predict`` returns it, the evaluation
    loop does not pass it back), started afresh where ``episode_start`` is true.
    """

    def __init__(self, model: Any, name: str) -> None:
        self.model = model
        self.name = name
        self._state: Any = None
        self._n = -1

    def reset(self, n_envs: int | None = None) -> None:
        """Forget every env's LSTM state."""
        self._state, self._n = None, -1

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        """Actions for one observation or a batch, with each env's LSTM state carried on."""
        obs = np.asarray(observation)
        n = 1 if obs.ndim == 1 else obs.shape[0]
        if n != self._n:
            self._state, self._n = None, n
        if episode_start is None:  # no flags: a new batch starts, a running one goes on
            start = np.full(n, self._state is None)
        else:
            start = np.asarray(episode_start, dtype=bool).reshape(n)
        act, self._state = self.model.predict(obs, state=self._state, episode_start=start, deterministic=deterministic)
        return act, state


def _plain(model: Any, name: str) -> Any:
    """A non-residual agent as a policy: recurrent ones carry their state (:class:`RecurrentAgent`)."""
    if getattr(getattr(model, "policy", None), "lstm_actor", None) is not None:
        return RecurrentAgent(model, name)
    return _named(model, name)


def _named(model: Any, name: str) -> Any:
    try:
        model.name = name
    except AttributeError:  # pragma: no cover - SB3 models take attributes
        pass
    return model
