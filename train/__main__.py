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
removed if it holds no saved model yet; a run that saved checkpoints keeps them.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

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
        folder = _flag(argv, ("-f", "--log-folder"), "logs")
        out += ["--storage", f"sqlite:///{folder}/{algo}/optuna.db", "--study-name", f"{algo}-{env.replace('/', '-')}"]
        out += ["--no-optim-plots"]
    train_kwargs = _values(argv, ("--env-kwargs",))
    if train_kwargs and _values(argv, ("--eval-env-kwargs",)) is None:
        kept = [kv for kv in train_kwargs if kv.split(":", 1)[0] != "max_episode_steps"]
        argv = [*argv, "--eval-env-kwargs", *kept, f"max_episode_steps:{EPISODE_STEPS}"]
    return out + argv


def _check(args: list[str]) -> None:
    """Refuse, in one line, what the zoo would answer with a page of usage."""
    from rl_zoo3.utils import ALGOS

    algo = _flag(args, ("--algo",), "sac")
    if algo not in ALGOS:
        raise ValueError(f"unknown --algo {algo!r}; the zoo knows {', '.join(sorted(ALGOS))}")
    recipe = HYPERPARAMS / f"{algo}.yml"  # the default -conf; a user's -conf comes later and wins
    if _flag(args, ("-conf", "--conf-file"), "") == str(recipe) and not recipe.is_file():
        shipped = sorted(p.stem for p in HYPERPARAMS.glob("*.yml"))
        raise ValueError(
            f"no shipped recipe {recipe} for --algo {algo!r} (shipped: {', '.join(shipped)}); pass -conf FILE"
        )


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


def main(argv: list[str] | None = None) -> int:
    """Run the zoo; errors -> one line, status 2, no half-made run folder."""
    args = zoo_argv(list(sys.argv[1:] if argv is None else argv))
    try:
        _check(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from rl_zoo3.train import train

    _RunFolder.path = None
    _RunFolder.install()
    sys.argv = ["python -m train", *args]
    try:
        train()
    except Exception as exc:  # noqa: BLE001 - the CLI's one-line message
        kept = _RunFolder.discard_if_unused()
        print(f"error: {type(exc).__name__}: {exc}".splitlines()[0] + kept, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
