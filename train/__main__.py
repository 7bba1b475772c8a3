"""``python -m train ARGS`` = ``python -m rl_zoo3.train`` with exo-gym's defaults in front of ARGS.

Defaults (a later ARGS flag wins): ``--env exo_gym/ExoKneeEHA-v0 --gym-packages exo_gym
train.search -conf train/hyperparams/{algo}.yml``; with ``-optimize`` also ``--storage
sqlite:///{log folder}/{algo}/optuna.db --study-name {algo}-{env} --no-optim-plots``.
Options may be given as ``--name value`` or ``--name=value``.

``--env-kwargs`` changes the training envs only: without ``--eval-env-kwargs`` the zoo
would give it to the evaluation env too (``rl_zoo3/exp_manager.py``), so that a shorter
training episode would also shorten every evaluation and the model selection. The
wrapper passes the same keyword arguments to the evaluation env, with the protocol's
episode length (``max_episode_steps:20000``).

An error is one line on stderr and exit status 2. The run folder this process made is
removed if it holds no saved model yet (and so are the ``<log folder>/<algo>`` and log
folders it made, if they are left empty); a run that saved checkpoints keeps them. Refused
before the zoo starts: a budget ``-n`` below 1 (the zoo would read it as "the recipe's"), a
``-conf`` that is not a readable YAML mapping, a ``.py`` file or a module, a ``--storage``
file whose folder does not exist; a malformed ``key:value`` of ``-params``, ``--env-kwargs``
or ``--eval-env-kwargs`` is named. Ctrl-C during training saves the model (the zoo);
during set-up it ends with one line, exit status 130 and no run folder.
"""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from baselines.protocol import EPISODE_STEPS

HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"


def _split_equals(argv: list[str]) -> list[str]:
    """``--name=value`` -> ``--name value`` (the zoo accepts both; the wrapper reads the split form)."""
    out: list[str] = []
    for a in argv:
        if a.startswith("-") and "=" in a and not a.startswith("-params") and a.split("=", 1)[0].lstrip("-"):
            out += a.split("=", 1)
        else:
            out.append(a)
    return out


def _flag(argv: list[str], names: tuple[str, ...], default: str) -> str:
    values = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in names]
    return values[-1] if values else default


def _values(argv: list[str], names: tuple[str, ...]) -> list[str] | None:
    """The values after the last of ``names`` (up to the next option), or None if absent."""
    at = [i for i, a in enumerate(argv) if a in names]
    if not at:
        return None
    vals = []
    for a in argv[at[-1] + 1 :]:
        if a.startswith("-") and not a[1:2].isdigit():
            break
        vals.append(a)
    return vals


def zoo_argv(argv: list[str]) -> list[str]:
    """The ``rl_zoo3.train`` command line for ``python -m train argv``."""
    argv = _split_equals(argv)
    algo, env = _flag(argv, ("--algo",), "sac"), _flag(argv, ("--env",), "exo_gym/ExoKneeEHA-v0")
    out = ["--algo", algo, "--env", env, "--gym-packages", "exo_gym", "train.search", "-conf", str(HYPERPARAMS / f"{algo}.yml")]  # fmt: skip
    if {"-optimize", "--optimize-hyperparameters"} & set(argv):
        out += ["--storage", _default_storage(argv), "--study-name", f"{algo}-{env.replace('/', '-')}"]
        out += ["--no-optim-plots"]
    train_kwargs = _values(argv, ("--env-kwargs",))
    if train_kwargs and _values(argv, ("--eval-env-kwargs",)) is None:
        kept = [kv for kv in train_kwargs if kv.split(":", 1)[0] != "max_episode_steps"]
        argv = [*argv, "--eval-env-kwargs", *kept, f"max_episode_steps:{EPISODE_STEPS}"]
    return out + argv


_CONF_FORMS = (
    "expected a YAML file (.yml or .yaml) that maps env IDs (or 'default') to hyperparameters, "
    "a .py file that defines `hyperparams`, or an importable Python module that does"
)


def _check_conf(conf: str) -> None:
    """Refuse a ``-conf`` the zoo would fail on with a message that does not name it."""
    path = Path(conf)
    if conf.endswith((".yml", ".yaml")):
        if not path.is_file():
            raise ValueError(f"-conf {conf}: no such file")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ValueError(f"-conf {conf} is not valid YAML ({' '.join(str(exc).split())})") from None
        if not isinstance(data, dict) or not data:
            raise ValueError(f"-conf {conf} holds {type(data).__name__} {data!r:.40}; {_CONF_FORMS}")
        for key, entry in data.items():
            if not isinstance(entry, dict):
                raise ValueError(
                    f"-conf {conf}: the entry {key!r} is {type(entry).__name__} {entry!r:.40}, "
                    "expected a mapping of hyperparameters (n_timesteps, policy, ...)"
                )
    elif conf.endswith(".py"):
        if not path.is_file():
            raise ValueError(f"-conf {conf}: no such file")
    else:
        if path.exists():
            raise ValueError(f"-conf {conf}: {_CONF_FORMS}; this is a file without such an ending")
        try:
            found = importlib.util.find_spec(conf) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise ValueError(f"-conf {conf}: no such file or module; {_CONF_FORMS}")


def _storage_path(storage: str) -> Path | None:
    """The file of an SQLite URL or a journal file, else None (a server URL)."""
    if storage.startswith("sqlite:///"):
        return Path(storage.removeprefix("sqlite:///"))
    if "://" not in storage:
        return Path(storage)
    return None


def register_algos() -> None:
    """Add exo-gym's algorithms to the zoo's table (``ppo_lag``: :class:`train.lagrangian.PPOLagrangian`)."""
    from rl_zoo3.utils import ALGOS

    from train.lagrangian import PPOLagrangian

    ALGOS.setdefault("ppo_lag", PPOLagrangian)


def _check(args: list[str]) -> None:
    """Refuse, in one line, what the zoo would answer with a page of usage, a traceback or a silent default."""
    from rl_zoo3.utils import ALGOS

    register_algos()

    algo = _flag(args, ("--algo",), "sac")
    if algo not in ALGOS:
        raise ValueError(f"unknown --algo {algo!r}; the zoo knows {', '.join(sorted(ALGOS))}")
    recipe = HYPERPARAMS / f"{algo}.yml"  # the default -conf; a user's -conf comes later and wins
    conf = _flag(args, ("-conf", "--conf-file"), "")
    if conf == str(recipe) and not recipe.is_file():
        shipped = sorted(p.stem for p in HYPERPARAMS.glob("*.yml"))
        raise ValueError(
            f"no shipped recipe {recipe} for --algo {algo!r} (shipped: {', '.join(shipped)}); pass -conf FILE"
        )
    _check_conf(conf)
    budget = _flag(args, ("-n", "--n-timesteps"), "")
    if budget:
        try:
            n = int(budget)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(
                f"-n {budget}: the training budget must be a positive integer number of env steps "
                "(leave -n out for the recipe's n_timesteps)"
            )
    storages = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--storage"]
    if storages and storages[-1] != _default_storage(args):
        path = _storage_path(storages[-1])
        if path is not None and not path.parent.is_dir():
            raise ValueError(f"--storage {storages[-1]}: the folder {path.parent} does not exist; create it first")


def _native_choice(args: list[str]) -> list[str]:
    """``--vec-env native`` (the default) -> the zoo's default, with ``EXO_GYM_VEC_ENV`` telling :mod:`train.native`."""
    import os

    from train.native import ENV_VAR

    choice = _flag(args, ("--vec-env",), "native")
    if choice not in ("native", "dummy", "subproc"):
        raise ValueError(f"--vec-env {choice!r}: expected native (the default), dummy or subproc")
    os.environ[ENV_VAR] = "dummy" if choice == "dummy" else "native"
    if choice != "native":
        return args
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
        elif a == "--vec-env":
            skip = True
        else:
            out.append(a)
    return out


def _default_storage(args: list[str]) -> str:
    """The ``--storage`` that :func:`zoo_argv` puts in front for ``-optimize``."""
    folder = _flag(args, ("-f", "--log-folder"), "logs")
    return f"sqlite:///{folder}/{_flag(args, ('--algo',), 'sac')}/optuna.db"


def _install_store_dict_check() -> None:
    """Make the zoo's ``key:value`` options (``-params``, ``--env-kwargs``, ...) name a malformed item.

    The zoo reads ``-p nosuch=1`` (``-p`` abbreviates ``-params``) as the key ``nosuch=1``
    with an empty value and fails in ``eval('')`` with a bare SyntaxError. The replacement
    reads the same items the same way (the value is evaluated in ``rl_zoo3.utils``' namespace,
    as the zoo does) and raises a ValueError naming the option, the item and the form.
    """
    import rl_zoo3.utils

    store = rl_zoo3.utils.StoreDict
    if getattr(store.__call__, "_exo_gym", False):
        return

    def __call__(self: Any, parser: Any, namespace: Any, values: Any, option_string: str | None = None) -> None:
        form = 'expected key:value with a Python value, e.g. learning_rate:0.001 or policy_kwargs:"dict(net_arch=[64])"'
        arg_dict = {}
        for item in values:
            key, sep, value = item.partition(":")
            if not sep or not key or not value.strip():
                raise ValueError(f"argument {option_string}: malformed {item!r}: {form}")
            try:
                arg_dict[key] = eval(value, vars(rl_zoo3.utils))  # noqa: S307 - the zoo evaluates these too
            except Exception as exc:  # noqa: BLE001 - any error of the user's expression
                raise ValueError(
                    f"argument {option_string}: cannot evaluate the value of {item!r} ({type(exc).__name__}: {exc}); "
                    f"{form}"
                ) from None
        setattr(namespace, self.dest, arg_dict)

    __call__._exo_gym = True  # type: ignore[attr-defined]
    store.__call__ = __call__  # type: ignore[method-assign]


class _RunFolder:
    """Records the run folder the zoo's ExperimentManager of this process makes."""

    path: Path | None = None

    @classmethod
    def install(cls) -> None:
        from rl_zoo3.exp_manager import ExperimentManager

        if getattr(ExperimentManager.__init__, "_exo_gym", False):
            return
        init = ExperimentManager.__init__

        def __init__(self: Any, *a: Any, **k: Any) -> None:
            init(self, *a, **k)
            cls.path = Path(self.save_path)

        __init__._exo_gym = True  # type: ignore[attr-defined]
        ExperimentManager.__init__ = __init__  # type: ignore[method-assign]

    @classmethod
    def discard_if_unused(cls) -> str:
        """Remove this process's run folder unless it holds a saved model; say what was done."""
        p = cls.path
        if p is None or not p.is_dir():
            return ""
        saved = sorted(q.name for q in p.rglob("*.zip"))
        if saved:
            return f" (kept {p}: it holds {len(saved)} saved model(s))"
        shutil.rmtree(p, ignore_errors=True)
        return ""


def _remove_new_empty(folders: list[Path]) -> None:
    """Remove each of ``folders`` (innermost first) that is now an empty folder."""
    for d in folders:
        try:
            d.rmdir()  # only an empty folder
        except OSError:
            pass


def main(argv: list[str] | None = None) -> int:
    """Run the zoo; errors -> one line, status 2, no half-made run folder; Ctrl-C in set-up -> one line, 130."""
    args = zoo_argv(list(sys.argv[1:] if argv is None else argv))
    _RunFolder.path = None
    new: list[Path] = []
    try:
        try:
            _check(args)
            args = _native_choice(args)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        from rl_zoo3.train import train

        folder = Path(_flag(args, ("-f", "--log-folder"), "logs"))
        new = [d for d in (folder / _flag(args, ("--algo",), "sac"), folder) if not d.exists()]
        _RunFolder.install()
        _install_store_dict_check()
        sys.argv = ["python -m train", *args]
        train()
    except KeyboardInterrupt:  # during training the zoo catches it and saves the model; this is before
        kept = _RunFolder.discard_if_unused()
        _remove_new_empty(new)
        print(f"interrupted before training started: no model saved{kept}", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the CLI's one-line message
        kept = _RunFolder.discard_if_unused()
        _remove_new_empty(new)
        print(f"error: {type(exc).__name__}: {exc}".splitlines()[0] + kept, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
