"""The compiled programs of one sweep: built ahead of time, kept per shape, compile time apart.

A sweep runs the same few programs (first-frame features, init, chunk
features, steps) on every sequence of a frame size, so each is lowered and
compiled once (``jax.jit(...).lower(...).compile()``), timed, and kept in the
:class:`Programs` object that the sweep owns: nothing is global, and two
sweeps in one process do not share counters. Whether a program came from
JAX's persistent compilation cache is read from ``jax.monitoring`` events,
with a listener registered only while that program compiles.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Hashable, Iterator

import jax

from jaxsal import program_memory

__all__ = ["SweepStats", "Programs", "count_compilations"]

_HIT = "/jax/compilation_cache/cache_hits"
_MISS = "/jax/compilation_cache/cache_misses"
_COMPILE = "/jax/core/compile/backend_compile_duration"


@dataclasses.dataclass
class SweepStats:
    """Where a sweep's time went.

    Attributes:
      compile_seconds: ahead-of-time lowering + compiling (or loading from the
        persistent cache) of the sweep's programs.
      run_seconds: everything else inside the sweep (load, features, steps, metrics).
      load_seconds: decoding frames (part of ``run_seconds``).
      programs: programs built; ``cache_hits`` of them came from JAX's
        persistent compilation cache (0 when it is off).
      config_frames: configuration-frames tracked (padding rows excluded).
      duplicates: configurations identical to an earlier one (same id), run once.
    """

    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    load_seconds: float = 0.0
    programs: int = 0
    cache_hits: int = 0
    cache_misses: int = 0
    config_frames: int = 0
    duplicates: int = 0

    def as_dict(self) -> dict:
        """The fields as a JSON-ready dict."""
        return dataclasses.asdict(self)


@contextlib.contextmanager
def _events() -> Iterator[dict[str, int]]:
    """Counts of ``jax.monitoring`` events recorded inside the ``with`` block."""
    counts: dict[str, int] = {}

    def listen(event: str, **_):
        counts[event] = counts.get(event, 0) + 1

    jax.monitoring.register_event_listener(listen)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_listener(listen)


@contextlib.contextmanager
def count_compilations() -> Iterator[dict[str, int]]:
    """Counts XLA backend compilations inside the ``with`` block (``["compiles"]``).

    From ``jax.monitoring``'s compile-duration events, so it counts what JAX
    really compiled (a cached ``jit`` call counts 0).

    Example:
        >>> import jax, jax.numpy as jnp
        >>> f = jax.jit(lambda x: x + 1)
        >>> x, y = jnp.float32(1), jnp.float32(2)  # made outside: a process's first float32 scalar compiles a conversion
        >>> with count_compilations() as c:
        ...     _ = f(x); _ = f(y)
        >>> c["compiles"]
        1
    """
    counts = {"compiles": 0}

    def listen(event: str, duration_secs: float, **_):
        if event == _COMPILE:
            counts["compiles"] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


class Programs:
    """Compiled programs by ``(name, key)``, built on first use and timed into ``stats``.

    Registered with :func:`jaxsal.program_memory.register`: when the process nears its limit
    on memory mappings, a new program's build first drops every kept one (:meth:`release`);
    those still needed are built again on their next use (from the persistent cache where it
    is on), the same programs."""

    def __init__(self, stats: SweepStats | None = None):
        self.stats = SweepStats() if stats is None else stats
        self._compiled: dict[tuple, Callable] = {}
        program_memory.register(self)

    def release(self) -> None:
        """Drop every kept program (they are built again on their next :meth:`get`)."""
        self._compiled.clear()

    def __len__(self) -> int:
        return len(self._compiled)

    def get(self, name: str, key: Hashable, build: Callable[[], Callable], args: tuple) -> Callable:
        """The program ``name`` for ``key``: ``build()`` (a ``jax.jit`` function) lowered
        and compiled for ``args`` the first time, the kept executable afterwards."""
        full = (name, key)
        prog = self._compiled.get(full)
        if prog is None:
            program_memory.relieve()
            t0 = time.perf_counter()
            with _events() as ev:
                prog = build().lower(*args).compile()
            self.stats.compile_seconds += time.perf_counter() - t0
            self.stats.programs += 1
            self.stats.cache_hits += ev.get(_HIT, 0)
            self.stats.cache_misses += ev.get(_MISS, 0)
            self._compiled[full] = prog
        return prog
