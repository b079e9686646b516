"""Checked convenience wrappers over the kernel: ``init``, ``step``, ``track``, ``track_batch``.

The traced kernel (:func:`jaxsal.kernel.build`) checks nothing; these
wrappers check frames, boxes and parameters on the host (ordinary Python
errors naming the problem, as ``jax.image`` does), compile one program per
``(config, frame size)`` and run it.

* ``init(key, config, params, frame, box, *, next_frame=None) -> TrackerState``
* ``step(key, config, params, state, frame) -> (TrackerState, Info)``
* ``track(key, config, params, frames, box) -> (TrackerState, Info)``: ``init``
  on frame 0, then ``config.chunk`` frames per compiled call (features of the
  chunk computed at once, ``step`` under ``lax.scan``). ``frames`` is a
  ``(T, H, W, 3)`` array or any iterable of frames or chunks (see
  :func:`track_chunks`); ``box`` is one OTB box ``(4,)`` or ``(K, 4)`` boxes
  of ``K`` targets in the same video, tracked in one compiled call with the
  frame features computed once for all of them.
* ``track_batch``: ``track`` for ``P`` parameter settings at once (vmapped).
* ``track_chunks``: the same as a generator of per-chunk results, so footage
  of any length is tracked in bounded memory.

Randomness: frame ``t`` uses ``jax.random.fold_in(key, t)`` (``t = 0`` is
``init``), so the boxes do not depend on the chunking or on how the frames
arrive; target ``k`` of a ``(K, 4)`` box uses ``fold_in(key, k)`` as its key.

Boxes: OTB ``(x, y, w, h)`` with 1-based pixel coordinates in and out
(:mod:`jaxsal.boxes`).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxsal import exported, kernel, program_memory
from jaxsal.config import TrackerConfig
from jaxsal.frames import as_chunks
from jaxsal.params import TrackerParams, check_params
from jaxsal.state import Info, TrackerState

__all__ = [
    "check_frames",
    "check_box",
    "frame_keys",
    "target_keys",
    "init",
    "step",
    "track",
    "track_batch",
    "track_chunks",
    "Segment",
]


# --------------------------------------------------------------------------- checks


def check_frames(frames, *, single: bool = False) -> None:
    """Raise ``ValueError`` / ``TypeError`` unless ``frames`` is ``(T, H, W, 3)``
    (``single``: ``(H, W, 3)``), non-empty, ``uint8`` or float."""
    shape = tuple(np.shape(frames))
    want = "(H, W, 3)" if single else "(T, H, W, 3)"
    if len(shape) != (3 if single else 4) or shape[-1] != 3:
        raise ValueError(f"frames must have shape {want} (RGB), got {shape}")
    if min(shape) < 1:
        raise ValueError(f"frames must be non-empty, got shape {shape}")
    dtype = np.dtype(getattr(frames, "dtype", np.asarray(frames).dtype))
    if dtype != np.uint8 and not np.issubdtype(dtype, np.floating):
        raise TypeError(f"frames must be uint8 or float in [0, 1], got {dtype}")


def check_box(box, height: int, width: int, *, origin: int = 1) -> np.ndarray:
    """Validate an OTB ``(x, y, w, h)`` start box for a ``height x width`` frame
    (``origin=0``: OpenCV's 0-based pixels, as :class:`jaxsal.Tracker` takes them).

    Returns:
      The box as a ``(4,)`` float64 array.

    Raises:
      ValueError: naming what is wrong (shape, non-finite, zero or negative
        size, or wholly outside the frame).
    """
    b = np.asarray(box, np.float64)
    if b.shape != (4,):
        raise ValueError(f"box must be (x, y, w, h), got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"box must be finite, got {b.tolist()}")
    x, y, w, h = b
    if w <= 0 or h <= 0:
        raise ValueError(f"box must have positive width and height, got w={w:g}, h={h:g}")
    if x - origin >= width or y - origin >= height or x - origin + w <= 0 or y - origin + h <= 0:
        where = " (0-based x, y, w, h)" if origin == 0 else ""
        raise ValueError(f"box {b.tolist()}{where} lies outside the {width}x{height} frame")
    return b


def _check_boxes(box, height: int, width: int) -> tuple[np.ndarray, bool]:
    """``(4,)`` or ``(K, 4)`` start boxes -> ``((K, 4) or (4,), multi)``."""
    b = np.asarray(box, np.float64)
    if b.ndim == 2 and b.shape[1] == 4 and b.shape[0] >= 1:
        for k, row in enumerate(b):
            try:
                check_box(row, height, width)
            except ValueError as exc:
                raise ValueError(f"target {k}: {exc}") from None
        return b, True
    return check_box(b, height, width), False


def frame_keys(key: jax.Array, start, n: int) -> jax.Array:
    """Keys of frames ``start .. start + n - 1``: ``fold_in(key, t)`` (independent of
    chunking). Traceable (``start`` may be a traced integer; ``n`` is static)."""
    return jax.vmap(lambda t: jax.random.fold_in(key, t))(start + jnp.arange(n, dtype=jnp.uint32))


def target_keys(key: jax.Array, n_targets: int) -> jax.Array:
    """Keys of ``n_targets`` targets tracked together: ``fold_in(key, k)``."""
    return frame_keys(key, 0, n_targets)


# --------------------------------------------------------------------------- compiled programs
# The features programs are compiled per (config, frame size, batching); the init and step programs
# per (config, batching) and the shapes of the features' canvases (kernel.canvas), so frames of
# nearby sizes share them. ``batch`` is None (one target, one setting), "params" (P settings;
# features per setting, as they depend on pft_sigma) or "targets" (K targets; features once for all).


@functools.partial(jax.jit, static_argnames=("config", "frame_hw", "batch"))
def _first_features(config, frame_hw, batch, params, frame, next_frame):
    """Frame 0's features (motion against frame 1 where known, as ``init`` documents)."""
    k = kernel.build(config, frame_hw)

    def one(p):
        prev = None if next_frame is None else k.intensity(next_frame)
        return jax.tree_util.tree_map(lambda a: a[0], k.features(p, frame[None], prev))

    return jax.vmap(one)(params) if batch == "params" else one(params)


def _init_state_fn(config, batch, key, params, feats, box):
    k = kernel.build(config, None)

    def one(kk, p, f, b):
        state = k.init(kk, p, f, b)
        return state, jax.tree_util.tree_map(lambda a: a[None], kernel.initial_info(config, state))

    if batch == "params":
        return jax.vmap(lambda p, f: one(key, p, f, box))(params, feats)
    if batch == "targets":
        return jax.vmap(lambda kk, b: one(kk, params, feats, b))(key, box)
    return one(key, params, feats, box)


# The init and step programs depend on the canvas, not the frame size, so they are also kept in the
# store of exported programs (jaxsal.exported, on where the compilation cache is): a new process reads
# them instead of tracing them again. Called by position.
_init_state = exported.stored(_init_state_fn, static_argnums=(0, 1))


def _init_at_fn(config, batch, index, key, params, feats, box):
    """``_init_state`` on frame ``index`` of a chunk's features (the slice inside the program)."""
    return _init_state_fn(config, batch, key, params, jax.tree_util.tree_map(lambda a: a[index], feats), box)


_init_at = exported.stored(_init_at_fn, static_argnums=(0, 1, 2))


def _init_program(config, frame_hw, batch, key, params, frame, box, next_frame, *, via_chunk=False):
    """Frame 0: its features, then ``init``, two compiled programs dispatched back to back.

    ``via_chunk`` (``track``'s one target, one setting, chunks of at least 2, NumPy frames of one
    dtype): frame 0's features come from the chunks' own features program, on the chunk
    ``[frame 1, frame 0, frame 0, ...]`` (frame 0's motion is then ``|I_0 - I_1|``, eq. 6's, as
    ``init`` documents; without a frame 1, ``[frame 0, frame 0, ...]``: no motion), so a new frame
    size compiles one features program, not two."""
    c = config.chunk
    if via_chunk and batch is None and c >= 2 and (next_frame is None or next_frame.dtype == frame.dtype):
        f0 = np.asarray(frame)
        f1 = f0 if next_frame is None else np.asarray(next_frame)
        chunk, _ = _pad(np.stack([f1, f0]), c)  # as large as any chunk the scan takes
        _, (h, w) = kernel.canvas(config, frame_hw)
        # prev as the later chunks' (init's output) is, or the features program compiles twice
        prev = exported.like_outputs(np.zeros((h, w), np.float32))
        feats = _chunk_features(config, frame_hw, batch, params, prev, chunk)
        return _init_at(config, batch, 1, key, params, feats, box)
    feats = _first_features(config, frame_hw, batch, params, frame, next_frame)
    return _init_state(config, batch, key, params, feats, box)


@functools.partial(jax.jit, static_argnames=("config", "frame_hw", "batch"))
def _chunk_features(config, frame_hw, batch, params, prev, frames):
    """The frame features of a chunk (per setting with ``batch="params"``: they depend on ``pft_sigma``),
    motion against ``prev`` (the state's ``prev_intensity``)."""
    k = kernel.build(config, frame_hw)
    if batch == "params":
        return jax.vmap(lambda p, q: k.features(p, frames, q))(params, prev)
    prev = prev[0] if batch == "targets" else prev  # the targets share the frames
    return k.features(params, frames, prev)


def _chunk_scan_fn(config, batch, key, start, params, state, feats, valid):
    """``step`` over a chunk's features (``start``: the first frame's index); the frames' keys are
    derived here, so no per-chunk host op compiles."""
    k = kernel.build(config, None)
    n = valid.shape[0]
    if batch == "targets":
        keys = jax.vmap(lambda kk: frame_keys(kk, start, n))(key)
        return jax.vmap(lambda kk, s: k.scan(kk, params, s, feats, valid))(keys, state)
    keys = frame_keys(key, start, n)
    if batch == "params":
        return jax.vmap(lambda p, s, f: k.scan(keys, p, s, f, valid))(params, state, feats)
    return k.scan(keys, params, state, feats, valid)


_chunk_scan = exported.stored(_chunk_scan_fn, static_argnums=(0, 1))


def _chunk_program(config, frame_hw, batch, key, start, params, state, frames, valid):
    """A chunk: its features, then ``step`` over them, as two compiled programs dispatched back to back
    (no host sync between them), as :class:`jaxsal.Tracker` does: XLA:CPU ran the two fused into one
    program ~1.2x slower per frame (DragonBaby, ``full``: 365 against 429 FPS in alternating calls,
    boxes bit for bit the same)."""
    feats = _chunk_features(config, frame_hw, batch, params, state.prev_intensity, frames)
    return _chunk_scan(config, batch, key, start, params, state, feats, valid)


@functools.partial(jax.jit, static_argnames=("config", "frame_hw"))
def _frame_features(config, frame_hw, params, state, frame):
    k = kernel.build(config, frame_hw)
    return jax.tree_util.tree_map(lambda a: a[0], k.features(params, frame[None], state.prev_intensity))


@functools.partial(jax.jit, static_argnames=("config",))
def _kernel_step(config, key, params, state, feats):
    return kernel.build(config, None).step(key, params, state, feats)


def _step_program(config, frame_hw, key, params, state, frame):
    """One frame: its features, then ``step``, two compiled programs dispatched back to back (see ``_chunk_program``)."""
    return _kernel_step(config, key, params, state, _frame_features(config, frame_hw, params, state, frame))


# --------------------------------------------------------------------------- frame by frame


def init(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frame: ArrayLike,
    box: ArrayLike,
    *,
    next_frame: ArrayLike | None = None,
) -> TrackerState:
    """Start tracking: target models from ``box`` in ``frame``, particles around it (§3 (1)).

    Args:
      key: PRNG key (required).
      config: static :class:`~jaxsal.config.TrackerConfig`.
      params: :class:`~jaxsal.params.TrackerParams` (scalars).
      frame: ``(H, W, 3)`` RGB frame, ``uint8`` or float in ``[0, 1]``.
      box: OTB ``(x, y, w, h)``, 1-based, with positive size and overlapping the frame.
      next_frame: the following frame, if known: eq. 6's motion of the first
        frame is then ``|I_1 - I_0|`` and the saliency model includes motion
        like every later frame's map (without it the first map has no motion
        term and the saliency model starts biased). :func:`track` passes it.

    Returns:
      :class:`~jaxsal.state.TrackerState`.

    Example:
      >>> import jax
      >>> from jaxsal import presets, synthetic
      >>> from jaxsal.tracker import init, step
      >>> clip = synthetic.synthetic_clip(n_frames=3, height=64, width=80)
      >>> cfg, prm = presets.preset("fused", n_particles=32)
      >>> state = init(jax.random.key(0), cfg, prm, clip.frames[0], clip.boxes[0], next_frame=clip.frames[1])
      >>> state, info = step(jax.random.key(1), cfg, prm, state, clip.frames[1])
      >>> info.box.shape
      (4,)
    """
    check_frames(frame, single=True)
    frame = jnp.asarray(frame)
    height, width = frame.shape[:2]
    if next_frame is not None:
        check_frames(next_frame, single=True)
        next_frame = jnp.asarray(next_frame)
        if next_frame.shape != frame.shape:
            raise ValueError(f"next_frame shape {tuple(next_frame.shape)} differs from frame shape {tuple(frame.shape)}")
    b = check_box(box, height, width)
    state, _ = _init_program(config, (height, width), None, key, check_params(params), frame, jnp.asarray(b, jnp.float32), next_frame)
    return state


def step(key: jax.Array, config: TrackerConfig, params: TrackerParams, state: TrackerState, frame: ArrayLike) -> tuple[TrackerState, Info]:
    """Track one ``(H, W, 3)`` frame (§3 (2)-(7)); pure.

    For precomputed features or inside your own ``jit``/``scan``, use the
    kernel's ``step`` (:func:`jaxsal.kernel.build`) instead.

    Args:
      key: PRNG key.
      config, params, state: as from :func:`init`.
      frame: ``(H, W, 3)`` RGB frame of the size ``init`` saw.

    Returns:
      ``(state, info)``.
    """
    check_frames(frame, single=True)
    frame = jnp.asarray(frame)
    return _step_program(config, tuple(frame.shape[:2]), key, check_params(params), state, frame)


# --------------------------------------------------------------------------- whole sequences


class Segment(NamedTuple):
    """One piece of a :func:`track_chunks` run.

    Attributes:
      start: index of its first frame.
      frames: its ``(n, H, W, 3)`` frames (as given).
      info: :class:`~jaxsal.state.Info` with a frame axis of length ``n``
        (after a leading ``P`` / ``K`` axis for a batch or several targets).
    """

    start: int
    frames: np.ndarray
    info: Info


def _pad(chunk: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """A short chunk padded to ``size`` (its last frame repeated) and the valid mask."""
    n = chunk.shape[0]
    valid = np.arange(size) < n
    if n < size:
        chunk = np.concatenate([chunk, np.repeat(chunk[-1:], size - n, axis=0)])
    return chunk, valid


def _host(info: Info, n: int, axis: int) -> Info:
    """``info`` as NumPy, its frame axis cut to ``n`` (on the host: no per-length compile)."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a).take(np.arange(n), axis=axis), info)


def track_chunks(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: ArrayLike | Iterable,
    box: ArrayLike,
    *,
    batch: bool = False,
    final: list | None = None,
) -> Iterator[Segment]:
    """Track chunk by chunk, yielding each piece's :class:`Segment` as soon as it is done.

    The first segment is frame 0 (``init``); then each holds up to
    ``config.chunk`` frames (one compiled call each; a short last chunk is
    padded so nothing recompiles). Memory does not grow with the length of the
    footage beyond the results the caller keeps.

    Args:
      key, config, params, box: as for :func:`track` (``params`` with ``(P,)``
        leaves when ``batch``).
      frames: a ``(T, H, W, 3)`` array, an iterable of frames or of chunks
        ``(n, H, W, 3)`` of any lengths, or a :class:`jaxsal.datasets.Sequence`
        (decoded in a background thread, :func:`jaxsal.frames.iter_chunks`).
        A bad frame mid-stream raises after the segments before it were yielded.
      batch: ``params`` is a batch of ``P`` settings.
      final: if a list, the final :class:`~jaxsal.state.TrackerState` is appended to it.
    """
    params = check_params(params, batched=batch)
    program_memory.relieve()  # a new sequence: drop old programs if the process is near its mapping limit
    chunks = as_chunks(frames, config.chunk)
    head = next(chunks, None)
    if head is None:
        raise ValueError("frames must hold at least one frame")
    height, width = head.shape[1:3]
    frame_hw = (int(height), int(width))
    boxes, multi = _check_boxes(box, height, width)
    if multi and batch:
        raise ValueError("several targets and a batch of parameters at once are not supported; vmap the kernel yourself")
    mode = "params" if batch else ("targets" if multi else None)
    axis = 0 if mode is None else 1
    upcoming = next(chunks, None) if head.shape[0] == 1 else None  # frame 1 for frame 0's motion
    nxt = head[1] if head.shape[0] > 1 else (None if upcoming is None else upcoming[0])
    # frame t's key is fold_in(key_k, t); target k's key_k is fold_in(key, k)
    base = target_keys(key, boxes.shape[0]) if multi else key
    k0 = jax.vmap(lambda k: jax.random.fold_in(k, 0))(base) if multi else jax.random.fold_in(key, 0)
    state, info0 = _init_program(config, frame_hw, mode, k0, params, head[0], jnp.asarray(boxes, jnp.float32), nxt,
                                 via_chunk=True)
    pending = (0, head[:1], info0, 1)

    def rest():
        if head.shape[0] > 1:
            yield 1, head[1:]
        start = head.shape[0]
        if upcoming is not None:
            yield start, upcoming
            start += upcoming.shape[0]
        for chunk in chunks:
            yield start, chunk
            start += chunk.shape[0]

    c = config.chunk
    pieces = rest()
    while True:  # steps follow the source's chunks (the first is one frame short)
        try:
            start, chunk = next(pieces)
        except StopIteration:
            break
        except Exception:  # a bad frame mid-stream: what was tracked before it comes out first
            yield Segment(pending[0], pending[1], _host(pending[2], pending[3], axis))
            raise
        padded, valid = _pad(chunk, c)
        state, info = _chunk_program(config, frame_hw, mode, base, jnp.uint32(start), params, state,
                                     jnp.asarray(padded), jnp.asarray(valid))
        # This chunk is queued; hand out the one before it while it runs.
        yield Segment(pending[0], pending[1], _host(pending[2], pending[3], axis))
        pending = (start, chunk, info, chunk.shape[0])
    yield Segment(pending[0], pending[1], _host(pending[2], pending[3], axis))
    if final is not None:
        final.append(state)


def _collect(segments: Iterator[Segment], axis: int) -> Info:
    infos = [s.info for s in segments]
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a, axis=axis), *infos)


def track(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: ArrayLike | Iterable,
    box: ArrayLike,
) -> tuple[TrackerState, Info]:
    """Track a target (or ``K`` targets) through ``T`` frames: ``init`` on frame 0, ``step`` on the rest.

    Frame-only features are computed ``config.chunk`` frames at a time;
    ``step`` runs under ``lax.scan``. Shapes are fixed per ``(config, frame
    size)``: a second call with the same shapes does not recompile, whatever
    ``T``. The same key gives the same boxes, however the frames are chunked.

    Args:
      key: PRNG key.
      config: :class:`~jaxsal.config.TrackerConfig`.
      params: :class:`~jaxsal.params.TrackerParams` of scalars.
      frames: ``(T, H, W, 3)`` RGB frames (NumPy or JAX), ``uint8`` or float in
        ``[0, 1]``; or an iterable of frames or chunks (a camera, a decoder).
      box: OTB ``(x, y, w, h)`` of the target in frame 0, or ``(K, 4)`` boxes of
        ``K`` targets tracked together (one compiled call; features shared).

    Returns:
      ``(final_state, info)``: every :class:`~jaxsal.state.Info` field has a
      leading axis ``T`` (``(K, T)`` for ``K`` targets, whose state has a
      leading ``K``); ``info.box[0]`` is the given box. With
      ``config.record_particles``, ``info.particles`` is ``(T, N, 4)`` and
      ``info.particle_weights`` ``(T, N)`` (frame 0: the initial cloud).

    Example:
      >>> import jax
      >>> from jaxsal import presets, synthetic
      >>> from jaxsal.tracker import track
      >>> clip = synthetic.synthetic_clip(n_frames=8, height=64, width=80)
      >>> cfg, prm = presets.preset("fused", n_particles=32, chunk=4)
      >>> _, info = track(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])
      >>> info.box.shape
      (8, 4)
    """
    final: list = []
    multi = np.ndim(box) == 2
    info = _collect(track_chunks(key, config, params, frames, box, final=final), axis=1 if multi else 0)
    return final[0], info


def track_batch(key: jax.Array, config: TrackerConfig, params: TrackerParams, frames: ArrayLike | Iterable,
                box: ArrayLike) -> tuple[TrackerState, Info]:
    """:func:`track` for a batch of ``P`` parameter settings at once (vmapped, one compile).

    Every leaf of ``params`` must be a ``(P,)`` array (scalars broadcast). All
    settings share the key, so setting ``p`` gets the boxes ``track`` would
    give it alone (up to float round-off).

    Returns:
      ``(final_states, info)`` with a leading axis ``P`` (info: ``(P, T, ...)``).
    """
    final: list = []
    info = _collect(track_chunks(key, config, params, frames, box, batch=True, final=final), axis=1)
    return final[0], info
