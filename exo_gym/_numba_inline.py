"""A compile-time fix for numba's IR inliner; the machine code it leads to is unchanged.

The kernels inline the physics into each batch loop with ``@njit(inline="always")``
(measured: calling the integrator as a separate compiled function instead costs the ideal
step about 30 % at N = 1024). numba (up to at least 0.68) makes that inlining
quadratic: ``InlineWorker.inline_ir`` deep-copies the callee's IR block by block, each
block with a fresh memo, so the callee's whole variable scope is copied once per block
(numba issue #8989, still open; the same copy is discussed in numba-cuda issue #688).
With the integrator inlined into the step and the step into its loops, that copying
was more than 90 % of the compile time: the first ``gym.make(...).step`` on a cold cache
took 127 s, 93 s of it to compile the ideal stepping loop.

:func:`apply` replaces that one copy by a single deep copy of all the blocks with one
memo, so they share one copied scope, as the original blocks share one scope. Nothing
else changes: the inlined IR, hence the generated code and every result, is the same
(``tests/exo_gym/test_golden.py`` checks the trajectories bit for bit with it applied).
It is applied on import of :mod:`exo_gym`, only if numba's source has exactly the
expected text; otherwise numba is left alone (correct, only slower to compile).
``EXO_GYM_NUMBA_INLINE_FIX=0`` disables it.
"""

from __future__ import annotations

import inspect
import os
import textwrap

__all__ = ["apply", "applied"]

_OLD = """\
            kernel_copy.blocks = {}
            for block_label, block in the_ir.blocks.items():
                new_block = copy.deepcopy(the_ir.blocks[block_label])
                kernel_copy.blocks[block_label] = new_block
            return kernel_copy"""
_NEW = """\
            kernel_copy.blocks = copy.deepcopy(the_ir.blocks)  # exo_gym: one memo for all blocks
            return kernel_copy"""

_applied = False


def applied() -> bool:
    """Whether the fix is in place in this process."""
    return _applied


def apply() -> bool:
    """Install the fix if numba's ``inline_ir`` has the expected source; return whether it is in place."""
    global _applied
    if _applied:
        return True
    if os.environ.get("EXO_GYM_NUMBA_INLINE_FIX", "1") == "0":
        return False
    from numba.core import inline_closurecall as ic

    try:
        src = inspect.getsource(ic.InlineWorker.inline_ir)
    except (OSError, TypeError):  # no source available
        return False
    if src.count(_OLD) != 1:
        return False
    src = textwrap.dedent(src.replace(_OLD, _NEW))
    namespace: dict = {}
    exec(compile(src, f"{ic.__file__} (patched by {__name__})", "exec"), ic.__dict__, namespace)  # noqa: S102
    fixed = namespace["inline_ir"]
    fixed.__qualname__ = ic.InlineWorker.inline_ir.__qualname__
    fixed.__module__ = ic.__name__
    ic.InlineWorker.inline_ir = fixed
    _applied = True
    return True
