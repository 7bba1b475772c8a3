"""The serial/threaded choice of exo_gym._jit.BatchKernel, on synthetic timings."""

from __future__ import annotations

import gc

import numba as nb
import numpy as np
import pytest

from exo_gym import _jit
from exo_gym._jit import PROBE_EVERY, PROBE_MAX, WINDOW, BatchKernel, _Choice

SERIAL, THREADED = 0, 1


def _warm(choice: _Choice, serial_s: float, threaded_s: float) -> None:
    """Drive a choice through its first calls (each variant timed WINDOW times)."""
    for _ in range(4 * WINDOW):
        v = choice.pick()
        choice.record(v, serial_s if v == SERIAL else threaded_s)
    for _ in range(WINDOW):
        choice.record(SERIAL, serial_s)
        choice.record(THREADED, threaded_s)


def _run(choice: _Choice, calls: int, serial_s: float, threaded_s: float) -> list[int]:
    picks = []
    for _ in range(calls):
        v = choice.pick()
        picks.append(v)
        choice.record(v, serial_s if v == SERIAL else threaded_s)
    return picks


def test_first_calls_time_each_variant_then_keep_the_faster():
    c = _Choice()
    assert c.pick() == SERIAL  # untimed compile call in BatchKernel: nothing recorded
    c.record(SERIAL, 8e-4)
    assert c.pick() == THREADED
    c.record(THREADED, 4e-4)
    picks = _run(c, PROBE_EVERY - 3, 8e-4, 4e-4)
    assert set(picks) == {THREADED}


def test_a_lone_slow_call_does_not_switch_variants():
    c = _Choice()
    _warm(c, 8e-4, 4e-4)
    c.record(THREADED, 4e-3)  # one call descheduled: 10x slower
    picks = _run(c, PROBE_EVERY - 2, 8e-4, 4e-4)
    assert picks.count(SERIAL) <= 1  # at most the periodic probe


def test_a_sustained_slow_down_switches_within_a_few_calls_and_back():
    c = _Choice()
    _warm(c, 8e-4, 4e-4)
    picks = _run(c, 2 * PROBE_EVERY, 8e-4, 3.2e-3)  # another process took the second core
    first_serial = picks.index(SERIAL)
    assert first_serial <= WINDOW // 2 + 1
    assert picks[first_serial:].count(THREADED) <= 3  # only probes
    picks = _run(c, 4 * PROBE_EVERY, 8e-4, 4e-4)  # the core is free again
    assert picks[-PROBE_EVERY + 2 :].count(THREADED) >= PROBE_EVERY - 3


def test_probes_that_confirm_the_choice_back_off_to_probe_max():
    c = _Choice()
    _warm(c, 8e-4, 4e-4)
    picks = _run(c, 6 * PROBE_MAX, 8e-4, 4e-4)
    probes = [k for k, v in enumerate(picks) if v == SERIAL]
    gaps = np.diff(probes).tolist()
    expected = []
    gap = PROBE_EVERY
    while gap < PROBE_MAX:
        gap *= 2
        expected.append(gap)
    assert gaps[: len(expected)] == expected
    assert set(gaps[len(expected) :]) == {PROBE_MAX}


def test_a_probe_that_finds_the_other_variant_faster_is_repeated_until_it_switches():
    c = _Choice()
    _warm(c, 4e-4, 8e-4)  # serial faster (the other process holds a core)
    _run(c, 4 * PROBE_MAX, 4e-4, 8e-4)  # probes backed off to PROBE_MAX
    picks = _run(c, 2 * PROBE_MAX, 8e-4, 4e-4)  # the core is free: threaded now faster
    first = picks.index(THREADED)
    assert first < PROBE_MAX
    assert picks[first : first + WINDOW // 2 + 1] == [THREADED] * (WINDOW // 2 + 1)  # probes at once, then switched
    assert picks[first + WINDOW // 2 + 1 :].count(SERIAL) <= 6  # only the backing-off probes


def test_batch_kernel_keeps_one_choice_per_batch_size(monkeypatch):
    calls = []

    class Fake:
        signatures = (object(),)  # warm: every call is timed

        def __init__(self, name):
            self.name = name

        def __call__(self, *args):
            calls.append((self.name, args[1] if self.name == "threaded" else args[1] - args[0]))
            return 0

    monkeypatch.setattr(_jit, "get_num_threads", lambda: 2)
    monkeypatch.setattr(_jit, "_num_threads", 2)
    monkeypatch.setattr(_jit.nb, "set_num_threads", lambda n: None)
    k = BatchKernel(Fake("rows"), Fake("threaded"))
    k(1024)
    k(4096)
    assert set(k._choices) == {1024, 4096}
    k(64)  # below the threshold: always serial, no choice kept
    assert 64 not in k._choices and calls[-1] == ("rows", 64)


# --- BoundKernel: the same loop without numba's type dispatch ------------------------------------
@nb.njit
def _double_rows(lo, hi, x, out):  # pragma: no cover - compiled
    for i in range(lo, hi):
        out[i] = 2.0 * x[i]
    return hi - lo


@nb.njit(parallel=True)
def _double_threaded(n, chunks, x, out):  # pragma: no cover - compiled
    done = 0
    for j in nb.prange(chunks):
        done += _double_rows(j * n // chunks, (j + 1) * n // chunks, x, out)
    return done


def test_bound_kernel_compiles_the_threaded_twin_only_when_it_first_runs(monkeypatch):
    k = BatchKernel(_double_rows, _double_threaded)
    x = np.arange(8.0)
    out = np.zeros(8)
    bound = k.bind(x, out)
    assert len(_double_rows.overloads) == 1 and len(_double_threaded.overloads) == 0
    assert bound(8, x, out) == 8 and np.array_equal(out, 2.0 * x)  # below the threshold: serial
    assert len(_double_threaded.overloads) == 0
    monkeypatch.setattr(_jit, "_num_threads", 2)
    n = _jit.PARALLEL_THRESHOLD
    x, out = np.arange(float(n)), np.zeros(n)
    for _ in range(4):  # the first calls time each variant, so the threaded twin runs (and compiles) among them
        out[:] = 0.0
        assert bound(n, x, out) == n and np.array_equal(out, 2.0 * x)
    assert len(_double_threaded.overloads) == 1
    assert bound._threaded == _double_threaded.overloads[next(iter(_double_threaded.overloads))].entry_point
    # compiled with the final full pass lowered, it can still be cached on disk
    assert not next(iter(_double_threaded.overloads.values())).library.has_dynamic_globals


def test_a_threaded_twins_first_call_lowers_only_the_final_full_pass_under_the_compiler_lock(monkeypatch):
    """Its first call sees the lowered full pass and holds the compiler lock; every other call, numba as it was."""
    from numba.core.compiler_lock import global_compiler_lock

    codegen = _jit._final_pass_codegen()
    assert codegen is not None  # numba 0.68's source: the pass is lowered here
    seen = []

    class Fake:
        def __init__(self, name):
            self.name = name

        def __call__(self, *args):
            seen.append((self.name, "_module_pass_manager" in vars(codegen), global_compiler_lock.is_locked()))
            return 0

    monkeypatch.setattr(_jit, "_num_threads", 2)
    monkeypatch.setattr(_jit.nb, "set_num_threads", lambda n: None)
    k = BatchKernel(Fake("rows"), Fake("threaded"))
    for _ in range(4):
        k(1024)
    threaded = [s for s in seen if s[0] == "threaded"]
    assert threaded[0] == ("threaded", True, True)  # its first call compiles
    assert len(threaded) >= 2 and all(s[1:] == (False, False) for s in threaded[1:])
    assert all(s[1:] == (False, False) for s in seen if s[0] == "rows")
    assert "_module_pass_manager" not in vars(codegen) and not global_compiler_lock.is_locked()


def test_the_lowered_pass_is_the_full_one_only_and_is_restored_after_an_exception(monkeypatch):
    from numba.core.compiler_lock import global_compiler_lock

    codegen = _jit._final_pass_codegen()
    calls = []
    monkeypatch.setattr(type(codegen), "_module_pass_manager", lambda self, **kw: calls.append(kw))
    with pytest.raises(RuntimeError, match="boom"), _jit._linked_code_as_compiled():
        codegen._module_pass_manager()  # the full pass, as _optimize_final_module builds it
        codegen._module_pass_manager(cost="cheap", opt=3)  # the inlining pass keeps its level
        raise RuntimeError("boom")
    assert calls == [{"opt": 0}, {"cost": "cheap", "opt": 3}]
    assert "_module_pass_manager" not in vars(codegen) and not global_compiler_lock.is_locked()


def test_a_first_call_that_compiles_prints_one_line_and_a_fast_one_nothing(monkeypatch, capsys):
    import threading
    import time

    from exo_gym import _jit

    monkeypatch.setattr(_jit, "COMPILE_NOTICE_AFTER_S", 0.05)
    monkeypatch.setattr(_jit, "_noticed", threading.Event())
    with _jit.compilation_notice():
        pass  # a call that loads from the cache: returns before the timer
    time.sleep(0.15)
    assert capsys.readouterr().err == ""
    for _ in range(2):
        with _jit.compilation_notice():
            time.sleep(0.3)  # a call that compiles
    err = capsys.readouterr().err
    assert err.count("compiling the numba kernels on first use") == 1 and err.count("\n") == 1


def test_the_collector_is_paused_for_a_compiling_call_and_restored_after_it():
    assert gc.isenabled()
    with _jit.compilation_notice():
        assert not gc.isenabled()
        with _jit.compilation_notice():  # nested: the inner one leaves the outer one's pause
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(RuntimeError), _jit.compilation_notice():
        raise RuntimeError("a failed compile")
    assert gc.isenabled()
    gc.disable()  # a process that keeps the collector off keeps it off
    try:
        with _jit.compilation_notice():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
