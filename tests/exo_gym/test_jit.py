"""The serial/threaded choice of exo_gym._jit.BatchKernel, on synthetic timings."""

from __future__ import annotations

from exo_gym import _jit
from exo_gym._jit import PROBE_EVERY, WINDOW, BatchKernel, _Choice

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


def test_the_variant_not_in_use_is_probed_every_probe_every_calls():
    c = _Choice()
    _warm(c, 8e-4, 4e-4)
    picks = _run(c, 3 * PROBE_EVERY, 8e-4, 4e-4)
    assert picks.count(SERIAL) == 3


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
    monkeypatch.setattr(_jit.nb, "set_num_threads", lambda n: None)
    k = BatchKernel(Fake("rows"), Fake("threaded"))
    k(1024)
    k(4096)
    assert set(k._choices) == {1024, 4096}
    k(64)  # below the threshold: always serial, no choice kept
    assert 64 not in k._choices and calls[-1] == ("rows", 64)
