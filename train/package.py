"""Ship a training run as a pretrained agent: ``python -m train.package RUN_DIR NAME``.

Copies the run's best model on the evaluation seeds 5000-5009 (``best/best_model.zip``,
else the final ``model.zip``) to ``train/pretrained/NAME/model.zip`` together with
``config.yml``, ``args.yml``, ``command.txt`` and ``record.json`` (training budget), and
records which model was shipped and the evaluation curve.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

from train.agents import PRETRAINED, PRETRAINED_DIR


def package(run_dir: str | Path, name: str) -> Path:
    """Copy ``run_dir`` into ``train/pretrained/name``; return the destination."""
    if name not in PRETRAINED:
        raise ValueError(f"name must be one of {list(PRETRAINED)}, got {name!r}")
    run = Path(run_dir)
    best = run / "best" / "best_model.zip"
    src = best if best.exists() else run / "model.zip"
    dst = PRETRAINED_DIR / name
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst / "model.zip")
    for f in ("config.yml", "args.yml", "command.txt"):
        shutil.copyfile(run / f, dst / f)
    record = json.loads((run / "record.json").read_text())
    record["shipped_model"] = "best on eval seeds 5000-5009" if src == best else "final"
    ev = run / "eval" / "evaluations.npz"
    if ev.exists():
        data = np.load(ev)
        record["eval_curve"] = {
            "timesteps": data["timesteps"].tolist(),
            "mean_reward": data["results"].mean(axis=1).round(2).tolist(),
        }
    (dst / "record.json").write_text(json.dumps(record, indent=2))
    return dst


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m train.package RUN_DIR NAME")
    print(package(sys.argv[1], sys.argv[2]))
