"""Argument checks shared by the configuration dataclasses: clear errors naming the argument.

Numbers may be Python or numpy scalars (``np.float32(5e-4)`` is a valid ``k_c_m``);
booleans, strings, complex numbers and other objects are not numbers here.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numba as nb
import numpy as np

__all__ = [
    "as_int", "as_number", "as_range", "check_numbers", "check_range", "normalise_fields", "validate_action_single",
    "validate_actions", "validate_actions_into",
]  # fmt: skip


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def as_number(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    finite: bool = True,
    lo: float = -math.inf,
    hi: float = math.inf,
) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name``."""
    if not _is_real(value):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (finite and not math.isfinite(v)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and not v >= 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must lie in [{lo}, {hi}], got {value!r}")
    return v


def as_int(name: str, value: Any, lo: int, hi: int) -> int:
    """``value`` as an int in ``lo..hi`` (Python or numpy integer), or ``ValueError``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


def as_seed(value: Any, name: str = "seed") -> int | None:
    """A seed: ``None`` or an integer >= 0 (Python or numpy), returned as a Python int."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0 or None, got {name}={value!r}")
    return int(value)


def as_range(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf) -> tuple[float, float]:
    """A ``(low, high)`` pair of finite numbers within ``[lo, hi]``, low <= high."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2 and all(_is_real(v) for v in value)):
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}")
    a, b = float(value[0]), float(value[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if a > b:
        raise ValueError(f"{name} is inverted: low {a} > high {b}")
    if a < lo or b > hi:
        raise ValueError(f"{name} must lie within [{lo}, {hi}], got {value!r}")
    return a, b


def check_numbers(obj: Any, names: tuple[str, ...], **rules: Any) -> None:
    """Validate and normalise (to float) fields ``names`` of frozen dataclass ``obj``."""
    for name in names:
        v = as_number(f"{type(obj).__name__}.{name}", getattr(obj, name), **rules)
        object.__setattr__(obj, name, v)


def check_range(obj: Any, name: str, lo: float = -math.inf, hi: float = math.inf) -> None:
    """Validate and normalise field ``name`` of frozen dataclass ``obj`` as a (low, high) range in ``[lo, hi]``."""
    value = as_range(f"{type(obj).__name__}.{name}", getattr(obj, name), lo, hi)
    object.__setattr__(obj, name, value)


def normalise_fields(obj: Any, **values: Any) -> None:
    """Write normalised values into a frozen dataclass (from ``__post_init__``)."""
    for name, v in values.items():
        object.__setattr__(obj, name, v)


def validate_action_single(action: Any) -> float:
    """A single env's action as a finite float (fast path for float arrays of shape (1,)), else ``ValueError``."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        v = float(action[0])
        if math.isfinite(v):
            return v
    return float(validate_actions(action, 1, single=True)[0])


def validate_actions(action: Any, n: int, *, single: bool = False) -> np.ndarray:
    """Return actions as a finite (n,) float64 array or raise ``ValueError``.

    A single env takes shape (1,); a batch of ``n`` takes (n, 1) or (n,). Only real
    numbers are actions: complex, string, bool and object arrays are refused.
    """
    a = np.asarray(action)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"action must be a real numeric array, got dtype {a.dtype} ({np.asarray(action).tolist()!r})")
    a = a.astype(np.float64, copy=False)
    shapes = ((1,),) if single else ((n, 1), (n,))
    if a.shape not in shapes:
        raise ValueError(f"action must have shape {' or '.join(map(str, shapes))}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite (no NaN or inf), got {a.tolist()!r}")
    return np.ascontiguousarray(a.reshape(n))  # C-contiguous: the type the compiled entry points take


@nb.njit(cache=True, error_model="numpy")
def _copy_finite(src, dst):  # pragma: no cover - compiled
    """Write ``src`` into ``dst`` as float64; whether every entry was finite (one pass, no temporaries)."""
    finite = True
    for i in range(dst.shape[0]):
        x = np.float64(src[i])
        dst[i] = x
        finite &= np.isfinite(x)
    return finite


def validate_actions_into(action: Any, out: np.ndarray) -> None:
    """:func:`validate_actions` for a batch of ``out.shape[0]``, written into ``out`` (float64), or ``ValueError``.

    A float32 or float64 array of shape (n, 1) or (n,) is checked and copied in one compiled
    pass: a vector env's step right after the compiled loop spent 16-18 us in the numpy
    calls of :func:`validate_actions` and the copy, 4-5 us in this pass (N = 1024, measured
    alternately in one process). ``out`` is left unspecified if the actions are refused.
    """
    n = out.shape[0]
    if type(action) is np.ndarray and action.dtype in _FLOAT_ACTIONS and action.shape in ((n, 1), (n,)):
        if _copy_finite(action.reshape(n), out):
            return
    out[:] = validate_actions(action, n)  # any other input, and the error message


_FLOAT_ACTIONS = (np.dtype(np.float32), np.dtype(np.float64))
