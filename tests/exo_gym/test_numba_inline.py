"""The compile-time fix of numba's IR inliner (exo_gym/_numba_inline.py): in place, opt-out, correct."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import numba as nb
import pytest
from numba.core import inline_closurecall as ic

from exo_gym import _numba_inline


def _numba_has_the_slow_copy() -> bool:
    fn = ic.InlineWorker.inline_ir
    if _numba_inline.applied():
        return True  # it had it: the fix matched its text
    try:
        return _numba_inline._OLD in inspect.getsource(fn)
    except OSError:
        return False


def test_the_fix_is_in_place_where_numba_has_the_quadratic_copy():
    if not _numba_has_the_slow_copy():
        pytest.skip(f"numba {nb.__version__} no longer has the per-block copy: nothing to fix")
    assert _numba_inline.applied()
    assert "patched by exo_gym" in ic.InlineWorker.inline_ir.__code__.co_filename
    assert _numba_inline.apply()  # idempotent


def test_the_fix_can_be_turned_off():
    code = (
        "import exo_gym, exo_gym._numba_inline as f; from numba.core import inline_closurecall as ic; "
        "print(f.applied(), ic.InlineWorker.inline_ir.__code__.co_filename.endswith('inline_closurecall.py'))"
    )
    env = {**os.environ, "EXO_GYM_NUMBA_INLINE_FIX": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]


# A small tree of inline="always" functions: loops, branches, tuples, a callee used at several
# sites and inlined two levels deep, as in the kernels.
@nb.njit(inline="always")
def _leaf(x, k):  # pragma: no cover - compiled
    s = 0.0
    for j in range(k):
        s += x * j if j % 2 == 0 else -x / (j + 1)
    return s, s * s


@nb.njit(inline="always")
def _mid(x, k):  # pragma: no cover - compiled
    a, b = _leaf(x, k)
    c, d = _leaf(a + 1.0, k + 1)
    return a + b if c > d else c - d


@nb.njit
def _top(x, n):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(n):
        acc += _mid(x + i, i % 5) - _mid(x - i, 3)
    return acc


def test_code_inlined_with_the_fix_computes_what_python_does():
    for x, n in ((0.3, 7), (-2.5, 11), (10.0, 3)):
        assert _top(x, n) == _top.py_func(x, n)
