"""Keep a long process's compiled programs within the kernel's limit on memory mappings.

XLA's CPU backend loads every compiled program with LLVM's JIT, which maps its
code and data sections separately: a ``full`` tracker's features, init and step
programs for one canvas take ~1,770 mappings (``/proc/self/maps``), and JAX keeps every
program it compiled for as long as the process lives. Linux allows a process
``vm.max_map_count`` mappings (65,530 by default), so a process that compiles
programs for ~35 canvases or configurations (``jaxsal eval`` over many modes
and frame sizes, a sweep over a benchmark of many sizes, an experiment looping
over tracker configurations) fails in LLVM ("LLVM compilation error: Cannot
allocate memory") and then crashes, results unwritten.

:func:`relieve` is called where a new sequence or program starts
(:func:`jaxsal.track`, :class:`jaxsal.Tracker`, a sweep's
:class:`~jaxsal.sweep.Programs`): when the process holds more than
:data:`FRACTION` of its limit, it drops every compiled program JAX and the
registered holders keep (:func:`jax.clear_caches`, :func:`register`; JAX's
caches are the whole process's, so a host application's own ``jit`` programs
go too), which frees the mappings of every program nothing else still
references; the programs still needed are built again on their next call,
from the persistent compilation cache and the store of exported programs
where those are on (the ``jaxsal`` command turns both on). Results do not
change: a program compiled again is the same program. The check reads
``/proc/self/maps`` only after JAX has compiled something since the last
check, so steady-state calls pay nothing; inside :func:`holding` (what
:func:`jaxsal.runner.run_sequence` wraps its warm-up and timed run in, so a
drop never lands in a timed run) it does nothing. ``FRACTION = 1`` turns the
drops off. Where ``/proc`` is missing (not Linux) nothing happens.

Example:
    >>> from jaxsal import program_memory
    >>> program_memory.relieve()  # far below the limit: nothing dropped
    False
"""

from __future__ import annotations

import contextlib
import gc
import threading
import weakref
from collections.abc import Iterator

import jax

__all__ = ["FRACTION", "map_count", "map_limit", "relieve", "register", "releases", "holding"]

FRACTION = 0.5
"""Share of ``vm.max_map_count`` above which :func:`relieve` drops compiled programs (after a
drop: this share of the room left above what the drop could not free). Half leaves room for
the programs of a whole sequence (a few thousand mappings) and for LLVM's own mappings while
it compiles; 1 turns the drops off."""

_COMPILE = "/jax/core/compile/backend_compile_duration"
_lock = threading.Lock()
_compiles = 0  # backend compiles since the last check
_released = 0
_holders: weakref.WeakSet = weakref.WeakSet()
_floor: int | None = None  # mappings right after the last release (held by what is still referenced)
_held = 0  # depth of holding() blocks


def _count_compile(event: str, duration_secs: float, **_) -> None:
    global _compiles
    if event == _COMPILE:
        _compiles += 1


jax.monitoring.register_event_duration_secs_listener(_count_compile)


def map_count() -> int | None:
    """This process's memory mappings (lines of ``/proc/self/maps``), ``None`` without ``/proc``."""
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return None


def map_limit() -> int | None:
    """The kernel's ``vm.max_map_count``, ``None`` where it cannot be read."""
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def register(holder) -> None:
    """Have :func:`relieve` call ``holder.release()`` (drop the programs it keeps) when it
    drops programs. Held weakly: a holder that is garbage collected leaves the registry."""
    _holders.add(holder)


def releases() -> int:
    """How many times :func:`relieve` has dropped the compiled programs in this process."""
    return _released


@contextlib.contextmanager
def holding() -> Iterator[None]:
    """Inside the block :func:`relieve` drops nothing (e.g. between a warm-up and the timed run
    it warmed up); a check due is made at the next call after the block."""
    global _held
    with _lock:
        _held += 1
    try:
        yield
    finally:
        with _lock:
            _held -= 1


def relieve() -> bool:
    """Drop every compiled program if the process holds more than :data:`FRACTION` of its
    memory-mapping limit; return whether it did.

    Cheap when nothing was compiled since the last call (no file is read). After a drop the
    mappings still held by referenced programs set a floor, and the next drop waits until the
    process holds :data:`FRACTION` of the room between that floor and the limit above it, so
    programs in use are not rebuilt on every call.
    """
    global _compiles, _released, _floor
    with _lock:
        if _compiles == 0 or _held:
            return False
        _compiles = 0
        limit, count = map_limit(), map_count()
        if limit is None or count is None:
            return False
        floor = _floor or 0
        if count <= floor + FRACTION * (limit - floor):
            return False
        _released += 1
    # Outside the lock: a finalizer run by gc.collect() may call relieve() again.
    try:
        for holder in list(_holders):
            holder.release()
    finally:
        jax.clear_caches()
        gc.collect()
        with _lock:
            _floor = map_count()
            _compiles = 0
    return True


def _reset_for_tests(floor: int | None = None) -> None:
    """Forget the floor and the compile count (tests)."""
    global _floor, _compiles
    _floor, _compiles = floor, 0
