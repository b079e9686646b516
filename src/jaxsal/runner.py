"""Run the tracker on a sequence and time it honestly (compile apart from steady state).

The command line, the experiments and the benchmarks share this so that every
FPS figure in jaxsal is measured the same way: one warm-up run on the first
chunk compiles every program the run needs (shapes are static, so the real
run compiles nothing), then the run is timed piece by piece
(:func:`jaxsal.tracker.track_chunks`), waiting for each piece's result. A
piece's time is spread evenly over its frames for the per-frame times file;
frame 0's entry is the initialisation. Frames may be an array or a stream of
chunks (:func:`jaxsal.frames.iter_chunks`): the stream is consumed once, and
the caller sees each piece as it is done (``on_segment``), so boxes can be
written, and video frames drawn, while the footage is still being decoded.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import itertools
import sys
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

import jax
import numpy as np

from jaxsal import program_memory
from jaxsal.config import TrackerConfig
from jaxsal.frames import as_chunks
from jaxsal.params import TrackerParams
from jaxsal.state import Info
from jaxsal.tracker import Segment, track_chunks

__all__ = ["RunResult", "run_sequence", "release_memory"]


class RunResult(NamedTuple):
    """Outcome of :func:`run_sequence`.

    Attributes:
      boxes: ``(T, 4)`` float64 OTB ``x, y, w, h`` (frame 0 is the given box);
        ``(K, T, 4)`` for ``K`` targets.
      info: :class:`jaxsal.state.Info` as NumPy arrays, frame axis ``T``.
      frame_times: ``(T,)`` seconds per frame (steady state; ``[0]`` is init); with
        ``on_segment``, its time is included (the tracker runs the next chunk meanwhile).
      compile_seconds: warm-up time beyond its steady-state share (the compile).
      fps: frames per second over frames ``1..T-1`` in steady state (per
        frame of video, all targets together).
    """

    boxes: np.ndarray
    info: Info
    frame_times: np.ndarray
    compile_seconds: float
    fps: float


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or ``None`` (another C library or platform)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.malloc_trim
    except (OSError, AttributeError):
        return None


def release_memory() -> None:
    """Hands the heap's free pages back to the operating system (glibc ``malloc_trim(0)``; elsewhere nothing).

    XLA's compiler allocates hundreds of MiB while it compiles and frees them, but glibc keeps
    the freed pages: for ``full`` on 1280x720 frames the process held 892 MiB after compiling and
    565 MiB after this (experiments/results/bench_stream.md). Called once after the warm-up."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def _raise(error: BaseException):
    raise error
    yield  # a generator that raises when it is first advanced


def _prefix(frames, n: int, chunk: int):
    """The first ``n`` frames and an equivalent of ``frames`` to run after peeking at them.

    If the source fails while the prefix is read (a bad frame early in a stream),
    the error is raised again after the frames before it, as the source would.
    """
    if isinstance(frames, (np.ndarray, jax.Array)):
        return np.asarray(frames[:n]), frames
    it = iter(as_chunks(frames, chunk))
    taken, have, error = [], 0, None
    while have < n:
        try:
            piece = next(it, None)
        except Exception as exc:  # re-raised after the frames before it, below
            error = exc
            break
        if piece is None:
            break
        taken.append(piece)
        have += piece.shape[0]
    if not taken:
        if error is not None:
            raise error
        raise ValueError("frames must hold at least one frame")
    head = np.concatenate(taken)
    return head[:n], itertools.chain(taken, _raise(error) if error is not None else it)


def run_sequence(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: np.ndarray | Iterable,
    box,
    *,
    warmup: bool = True,
    on_segment: Callable[[Segment], None] | None = None,
) -> RunResult:
    """Track ``frames`` from ``box`` (OTB ``x, y, w, h``; ``(K, 4)`` for ``K`` targets),
    timing compile and steady state apart.

    Args:
      key: PRNG key.
      config, params: the tracker's configuration and parameters.
      frames: ``(T, H, W, 3)`` uint8 RGB, an iterable of frames or chunks, or a
        :class:`jaxsal.datasets.Sequence` (streamed from its files).
      box: the target's box in frame 0.
      warmup: compile first on a prefix (set ``False`` when the shapes are
        known to be compiled already).
      on_segment: called with every :class:`~jaxsal.tracker.Segment` (NumPy
        ``info``) as soon as it is done, in order.

    Returns:
      :class:`RunResult`.
    """
    multi = np.ndim(box) == 2
    axis = 1 if multi else 0
    program_memory.relieve()  # here, not between the warm-up and the timed run (holding() below)
    with program_memory.holding():
        return _run(key, config, params, frames, box, warmup, on_segment, axis)


def _run(key, config, params, frames, box, warmup, on_segment, axis) -> RunResult:
    compile_s, warm = 0.0, 0.0
    if warmup:
        head, frames = _prefix(frames, config.chunk + 1, config.chunk)
        t0 = time.perf_counter()
        for seg in track_chunks(key, config, params, head, box):
            jax.block_until_ready(seg.info)
        warm = time.perf_counter() - t0
        del head, seg  # a chunk of frames not to hold through the run
        release_memory()  # the compiler's transient memory, before the run's own
    infos, times = [], []
    t0 = time.perf_counter()
    for seg in track_chunks(key, config, params, frames, box):
        info = jax.tree_util.tree_map(np.asarray, seg.info)  # waits for the piece
        now = time.perf_counter()
        n = seg.frames.shape[0]
        times.append(np.full(n, (now - t0) / n))
        infos.append(info)
        # The next chunk is already queued and runs while the callback does, so a chunk's time
        # runs from the last one's arrival (callback included): with a slow callback the rate is
        # the pipeline's, not the tracker's alone (timing from the callback's end counted only
        # the part not hidden behind it: 8821 FPS for `jaxsal demo`).
        t0 = now
        if on_segment is not None:
            on_segment(seg._replace(info=info))
    info = jax.tree_util.tree_map(lambda *a: np.concatenate(a, axis=axis), *infos)
    times = np.concatenate(times)
    n_total = times.shape[0]
    if warmup:
        steady_share = float(np.sum(times[: min(n_total, config.chunk + 1)]))
        compile_s = max(0.0, warm - steady_share)
    steady = float(np.sum(times[1:]))
    fps = (n_total - 1) / steady if steady > 0 and n_total > 1 else float("nan")
    return RunResult(np.asarray(info.box, np.float64), info, times, compile_s, fps)
