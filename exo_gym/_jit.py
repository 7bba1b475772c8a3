"""One helper for every compiled batch loop: serial and threaded twins, chosen by measurement.

A batch loop exists twice: ``rows(lo, hi, ...)``, serial, and ``threaded(n, chunks, ...)``,
which runs ``rows`` on contiguous chunks in a ``prange``. They are two functions with two
names (numba's on-disk cache keys a function by its qualified name and ignores
``parallel=True``, so one function compiled both ways would share one cache entry), and
both run the same compiled ``rows``, so they agree bit for bit.

Threads and oversubscription. On this project's 2-core reference machine the threaded
vector env steps 1024 envs about 1.8x faster than the serial one when it has the machine
to itself, but two processes stepping at once with two spinning OpenMP threads each
collapse to about a quarter of that. So :class:`BatchKernel` does not trust the thread
count: it times its calls and keeps the faster variant, re-trying the other one now and
then (a *probe*): :data:`PROBE_EVERY` calls after a switch, then at doubling intervals up
to :data:`PROBE_MAX` while the probes confirm the choice. A probe that finds the other
variant faster is repeated at the next call, so a change is followed within a few calls.
Each variant's time is the median of its last :data:`WINDOW` calls, per batch size: on a
shared machine single calls are sometimes several times slower (the process or one
worker thread descheduled), and a moving average let one such call switch a process
alone to the serial loop for hundreds of calls (measured at N = 1024: runs at 1.45 M
env-steps/s instead of 2.1 M, in half the processes). The median ignores a lone slow
call and follows a sustained slow-down (two processes at once) within a few calls. The rows of a batch are independent, so both variants give
the same results bit for bit, and the choice changes only speed.

Thread count: ``EXO_GYM_NUM_THREADS`` (environment) or :func:`set_num_threads`; 1
disables the threaded twins. A kernel gives the count to numba (whose setting belongs to
the calling Python thread) once per thread and count, not at every call. Batches below
:data:`PARALLEL_THRESHOLD` run serially.

Dispatch. numba's dispatcher resolves the type of every argument at every call. The engine
passes the same arrays at every step, so it binds each loop once (:meth:`BatchKernel.bind`)
and calls the compiled entry points directly: at N = 1024 on two threads this took 10 us,
1.7 % of the bare step, off every call (measured in one process, alternating blocks).

Error model. The batch loops (here and in :mod:`baselines`) compile with numba's
``error_model="numpy"``: a float division by zero gives IEEE inf/NaN instead of raising
``ZeroDivisionError``, which removes a test and a branch from every division of the
inlined physics. The results of every division by a non-zero number are the same bits.
No division in the model has a zero divisor on a valid state; a non-finite state
terminates its episode (:mod:`exo_gym.task`). Measured on the ideal step: about 15 % faster.
"""

from __future__ import annotations

import gc
import os
import threading
import time

import numba as nb

__all__ = [
    "COMPILE_NOTICE_AFTER_S",
    "PARALLEL_THRESHOLD",
    "PROBE_EVERY",
    "PROBE_MAX",
    "BatchKernel",
    "BoundKernel",
    "compilation_notice",
    "get_num_threads",
    "set_num_threads",
]

#: Batches at least this large may use the threaded twin.
PARALLEL_THRESHOLD = 256
#: Calls from a switch to the first probe of the variant not in use.
PROBE_EVERY = 64
#: The longest interval between probes. Each probe of the slower variant costs one slow call
#: (at N = 1024 on 2 threads a serial step is about 2x a threaded one); at 64 calls the
#: probes cost the closed loop 1-3 % (A/B in one process), at 1024 about 0.1 %. The price:
#: after another process stops competing for the cores, the threaded loop may wait up to
#: this many calls to come back.
PROBE_MAX = 1024
#: A variant's time per call is the median of its last this many (warm) calls.
WINDOW = 5

_num_threads: int | None = None


def set_num_threads(n: int) -> None:
    """Threads for the threaded kernels (1: always serial); at most numba's ``NUMBA_NUM_THREADS``."""
    global _num_threads
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= nb.config.NUMBA_NUM_THREADS:
        raise ValueError(f"n must be an integer in 1..{nb.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS), got {n!r}")
    _num_threads = n


def get_num_threads() -> int:
    """Threads the threaded kernels use (``EXO_GYM_NUM_THREADS``, else numba's default)."""
    global _num_threads
    if _num_threads is None:
        env = os.environ.get("EXO_GYM_NUM_THREADS")
        if env is None:
            _num_threads = nb.config.NUMBA_NUM_THREADS
        else:
            try:
                set_num_threads(int(env))
            except ValueError as exc:
                raise ValueError(f"EXO_GYM_NUM_THREADS: {exc}") from None
    return _num_threads


class _Choice:
    """Serial or threaded for one batch size: the variant whose recent calls were faster."""

    __slots__ = ("best", "calls", "interval", "next_probe", "probing", "samples")

    def __init__(self) -> None:
        self.calls = 0
        self.samples: tuple[list[float], list[float]] = ([], [])  # seconds per call: serial, threaded
        self.best = 0  # the variant in use, once both are timed
        self.interval = PROBE_EVERY
        self.next_probe = PROBE_EVERY
        self.probing = False  # the last pick was a probe

    def pick(self) -> int:
        """0 (serial) or 1 (threaded) for the next call."""
        self.calls += 1
        serial, threaded = self.samples
        if not serial or not threaded:  # first calls: compile (untimed), then time each
            return 0 if not serial else 1
        self.probing = self.calls >= self.next_probe
        return 1 - self.best if self.probing else self.best

    def record(self, v: int, seconds: float) -> None:
        s = self.samples[v]
        s.append(seconds)
        if len(s) > WINDOW:
            del s[0]
        serial, threaded = self.samples
        if not serial or not threaded:
            return
        before = self.best
        self.best = 1 if _median(threaded) <= _median(serial) else 0
        if self.best != before:  # switched: probe the other variant again soon
            self.interval = PROBE_EVERY
            self.next_probe = self.calls + PROBE_EVERY
        elif self.probing and v != self.best:
            if seconds < _median(self.samples[self.best]):  # faster than the variant in use: look again at once
                self.interval = PROBE_EVERY
                self.next_probe = self.calls + 1
            else:  # confirmed: back off
                self.interval = min(2 * self.interval, PROBE_MAX)
                self.next_probe = self.calls + self.interval
        self.probing = False


def _median(x: list[float]) -> float:
    return sorted(x)[len(x) // 2]


class BatchKernel:
    """A compiled batch loop; call it as ``kernel(n, *args)`` with ``n`` the batch size.

    Args:
        rows: ``rows(lo, hi, *args)``, a serial njit function over rows ``lo..hi-1``.
        threaded: ``threaded(n, chunks, *args)``, an njit(parallel=True) function that
            calls ``rows`` on ``chunks`` contiguous chunks in a ``prange``. Both variants
            run the same compiled ``rows``, so they agree bit for bit.
    """

    def __init__(self, rows, threaded) -> None:
        self.rows = rows
        self.threaded = threaded
        self.__doc__ = rows.__doc__
        self._choices: dict[int, _Choice] = {}  # by batch size
        # whether each variant has run (so compiled) in this process: its first call is not timed
        self._ran = [False, False]
        self._serial_seen = False  # whether the serial loop has been called (so compiled or loaded)
        # the thread count last given to numba, and from which Python thread (numba's setting is per thread)
        self._threads_set = 0
        self._thread = 0

    def __call__(self, n: int, *args):
        """Run the loop over ``n`` rows; returns what ``rows`` returns (summed over chunks)."""
        return self._run(n, args, self.rows, self.threaded)

    def _run(self, n: int, args: tuple, rows, threaded):
        if n < PARALLEL_THRESHOLD:
            return rows(0, n, *args) if self._serial_seen else self._first_serial(n, args, rows)
        threads = _num_threads or get_num_threads()
        if threads < 2:
            return rows(0, n, *args) if self._serial_seen else self._first_serial(n, args, rows)
        choice = self._choices.get(n)
        if choice is None:
            choice = self._choices[n] = _Choice()
        v = choice.pick()
        t0 = time.perf_counter()
        if v:
            if self._threads_set != threads or threading.get_ident() != self._thread:
                nb.set_num_threads(threads)
                self._threads_set, self._thread = threads, threading.get_ident()
            if self._ran[1]:
                out = threaded(n, 4 * threads, *args)
            else:
                with compilation_notice(), _linked_code_as_compiled():
                    out = threaded(n, 4 * threads, *args)
        else:
            out = rows(0, n, *args) if self._serial_seen else self._first_serial(n, args, rows)
        if self._ran[v]:
            choice.record(v, time.perf_counter() - t0)
        else:
            self._ran[v] = True
        return out

    def _first_serial(self, n: int, args: tuple, rows):
        with compilation_notice():  # the first call compiles (or loads) the loop
            out = rows(0, n, *args)
        self._serial_seen = True
        return out

    def bind(self, *args) -> BoundKernel:
        """This loop for the argument types of ``args``, called without numba's type dispatch.

        For a front end that calls the loop with arguments of the same types at every
        step (the engine: its own arrays). numba's dispatch resolves the types of every
        argument at every call: on the engine's bundle of records it costs about as much
        as a single env's step, and 10 us per call of the threaded loop at N = 1024
        (1.7 % of the step; measured in one process, alternating blocks).
        """
        return BoundKernel(self, args)


def _entry_point(dispatcher, args: tuple):
    """The compiled overload of ``dispatcher`` for the types of ``args`` (compiled or loaded by a call before)."""
    return dispatcher.overloads[tuple(nb.typeof(a) for a in args)].entry_point


class BoundKernel:
    """A :class:`BatchKernel` fixed to one tuple of argument types (see :meth:`BatchKernel.bind`).

    Call it as ``bound(n, *args)`` with arguments of exactly the types it was bound
    with: the entry points do not check them. The serial entry point is resolved at
    once; the threaded one at its first use (a process that never steps a batch of
    :data:`PARALLEL_THRESHOLD` envs never compiles it).
    """

    __slots__ = ("_rows", "_threaded", "kernel")

    def __init__(self, kernel: BatchKernel, args: tuple) -> None:
        self.kernel = kernel
        with compilation_notice():
            kernel.rows(0, 0, *args)  # compiles (or loads) the serial overload for these types
        self._rows = _entry_point(kernel.rows, (0, 0, *args))
        self._threaded = self._first_threaded

    def _first_threaded(self, n: int, chunks: int, *args):
        with compilation_notice(), _linked_code_as_compiled():
            out = self.kernel.threaded(n, chunks, *args)
        self._threaded = _entry_point(self.kernel.threaded, (n, chunks, *args))
        return out

    def __call__(self, n: int, *args):
        """Run the loop over ``n`` rows (see :meth:`BatchKernel.__call__`)."""
        return self.kernel._run(n, args, self._rows, self._threaded)


class _linked_code_as_compiled:  # noqa: N801 - used as a context manager, like contextlib's
    """Around a threaded twin's first call: LLVM takes the linked serial loop's code as it was optimized.

    numba links the code of every called function into the caller's LLVM module and runs
    its full module optimization over the whole, linked code included. For a threaded twin
    the linked code is the serial loop, already optimized when it was compiled, so about
    half of the twin's first compilation optimized it a second time: 10.9 s against 5.5 s
    for the ideal stepping loop's twin, 14.8 s against 7.1 s for the chain's (one process,
    a slow hour). Inside this context the final module's full pass runs at level 0 (so it
    leaves the linked code as it was), while the twin's own functions keep their level-3 function passes
    and the module its inlining pass; the machine code is generated at the level numba
    started with. Floating-point results do not depend on the optimization level (numba
    does not enable fast-math here), so the twin agrees with the serial loop bit for bit
    (tested), and it ran as fast as the usual twin: 1.000 x at N = 1024, 1.007 x at 256 on
    the ideal loop, 0.95 x on the chain's (100 and 30 alternating rounds, one process). The
    twin stays cachable on disk (a whole compilation at level 0 is not: it keeps
    references to numba's dynamic globals).

    numba's compiler lock is held throughout, so no other thread compiles while the pass
    is lowered; an exception restores it. The pass is lowered only if numba's
    ``CPUCodeLibrary._optimize_final_module`` has the expected source (numba 0.68), as
    :mod:`exo_gym._numba_inline` checks its own; otherwise numba is left alone (correct,
    only slower to compile).
    """

    __slots__ = ("_codegen",)

    def __enter__(self) -> _linked_code_as_compiled:
        _compiler_lock().acquire()
        self._codegen = None
        try:
            codegen = _final_pass_codegen()
            if codegen is not None:
                full = codegen._module_pass_manager

                def module_pass_manager(**kwargs):
                    if kwargs.get("cost") is None:  # the full pass over the linked module
                        kwargs["opt"] = 0
                    return full(**kwargs)

                codegen._module_pass_manager = module_pass_manager
                self._codegen = codegen
        except BaseException:
            _compiler_lock().release()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self._codegen is not None:
            del self._codegen._module_pass_manager  # the class's method again
        _compiler_lock().release()


def _compiler_lock():
    from numba.core.compiler_lock import global_compiler_lock

    return global_compiler_lock


_FULL_PASS = "mpm_full, mpb_full = self._codegen._module_pass_manager()"


def _final_pass_codegen():
    """The CPU codegen of numba, if its final module's full pass is built as expected (else None)."""
    import inspect

    from numba.core import codegen as cg
    from numba.core.registry import cpu_target

    try:
        src = inspect.getsource(cg.CPUCodeLibrary._optimize_final_module)
        builder = inspect.getsource(cg.CPUCodegen._pass_builder)
    except (OSError, TypeError, AttributeError):  # no source available, or renamed
        return None
    if _FULL_PASS not in src or "kwargs.pop('opt', config.OPT)" not in builder:
        return None
    codegen = cpu_target.target_context.codegen()
    return codegen if "_module_pass_manager" not in vars(codegen) else None


#: A first call that takes longer than this prints :data:`_COMPILE_NOTICE` (numba compiling).
COMPILE_NOTICE_AFTER_S = 3.0
_COMPILE_NOTICE = (
    "exo-gym: compiling the numba kernels on first use (once per install and configuration, "
    "10-30 s each; then cached in __pycache__)"
)
_noticed = threading.Event()


class compilation_notice:  # noqa: N801 - used as a context manager, like contextlib's
    """Around a call that may compile: if it runs longer than :data:`COMPILE_NOTICE_AFTER_S`, print one line.

    The line goes to stderr once per process, from a timer thread (numba's compiler is
    Python code, so the timer runs while it works). A call that loads its kernels from
    the cache, or is already compiled, returns before the timer fires and prints nothing.

    Python's cyclic garbage collector is paused for the call (and restored after it, if it
    was on). numba's compiler allocates millions of short-lived objects, so the collector
    runs often and traverses a large heap: on one core, a tier's vector env's first reset
    and step took 20.0-21.3 s with it paused against 23.1-24.7 s with it running, in three
    alternating pairs (85 MB more at the peak: 379 against 294 MB). Nothing is leaked: the
    garbage is collected at the collector's next run after the call.
    """

    __slots__ = ("_gc", "_timer")

    def __enter__(self) -> compilation_notice:
        self._timer = None
        if not _noticed.is_set():
            self._timer = threading.Timer(COMPILE_NOTICE_AFTER_S, _notice)
            self._timer.daemon = True
            self._timer.start()
        self._gc = gc.isenabled()
        gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._gc:
            gc.enable()
        if self._timer is not None:
            self._timer.cancel()


def _notice() -> None:
    import sys

    if not _noticed.is_set():
        _noticed.set()
        print(_COMPILE_NOTICE, file=sys.stderr, flush=True)
