"""An OpenCV-style stateful tracker object over the pure kernel: :class:`Tracker`.

``cv2.Tracker`` users write ``tracker.init(frame, box)`` once and then
``ok, box = tracker.update(frame)`` per frame; :class:`Tracker` keeps that
shape (and OpenCV's conventions) on top of :func:`jaxsal.kernel.build`:

* Frames are ``(H, W, 3)`` ``uint8`` in **BGR** order by default, as
  ``cv2.VideoCapture`` and ``cv2.imread`` give them (``rgb=True`` for RGB).
  The channel flip happens inside the compiled features program, so no host copy is made.
* Boxes are OpenCV's ``(x, y, w, h)`` in **0-based** pixels (the top-left
  pixel is ``(0, 0)``); :mod:`jaxsal.boxes` converts them to and from OTB's
  1-based boxes. ``update`` returns the box as four Python floats (OpenCV
  returns ints: round them for ``cv2.rectangle``).
* ``ok`` is ``not info.lost`` (the confidence is at least ``lost_below``).

It is the same tracker as :func:`jaxsal.track`: the same preset, the same
keys (frame ``t`` uses ``jax.random.fold_in(key(seed), t)``, ``t = 0`` the
initialisation) and the same start: ``init`` only checks and stores the first
frame, and the first ``update`` initialises on it with the new frame as
eq. 6's "next frame" (as :func:`jaxsal.track` does) before tracking the new
frame. Parameters are checked once, in the constructor; the compiled
programs (:class:`Programs`: a frame's features, initialisation, one step)
are built once per frame size and process (initialisation and step once per
bucket of sizes, :func:`jaxsal.kernel.canvas`) and shared by every
:class:`Tracker` of the same configuration (BGR or RGB, any seed, any
parameter values: those are traced), so ``init`` on frames of a new size
compiles once and frames of a size seen before compile nothing.

Per ``update`` the host does only this: check the frame's shape and dtype,
dispatch the features (the frame copied in by the call itself) and the step (asynchronously, back
to back) and wait for one ``(6,)`` transfer (box, confidence, lost); nothing
is retraced, rebuilt or converted to NumPy (:attr:`Tracker.info` converts
the last :class:`~jaxsal.state.Info` only when asked).

Example:
    >>> import numpy as np, jaxsal
    >>> clip = jaxsal.synthetic.synthetic_clip(n_frames=4, height=48, width=64)
    >>> bgr = clip.frames[..., ::-1]                       # what cv2 gives
    >>> tracker = jaxsal.Tracker("color", n_particles=16)
    >>> x, y, w, h = clip.boxes[0] - [1, 1, 0, 0]          # OTB 1-based -> OpenCV 0-based
    >>> tracker.init(bgr[0], (x, y, w, h))
    >>> ok, box = tracker.update(bgr[1])
    >>> len(box), 0.0 <= tracker.confidence <= 1.0, tracker.info.box.shape
    (4, True, (4,))
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxsal import exported, kernel, program_memory
from jaxsal.boxes import cv_to_xywh, xywh_to_cv
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams, check_params
from jaxsal.presets import preset
from jaxsal.state import Info, TrackerState
from jaxsal.tracker import check_box

__all__ = ["Tracker", "programs"]


class Programs(NamedTuple):
    """The compiled programs of one ``(config, frame size)`` (``init`` and ``step`` are shared by
    every frame size whose maps have the same canvas, :func:`jaxsal.kernel.canvas`).

    Attributes:
      features: ``(params, bgr, frame, prev_intensity) -> Features``: one
        ``(H, W, 3)`` uint8 frame's features (motion against ``prev_intensity``);
        ``bgr`` is a traced bool (the frame's channel order, flipped inside:
        one program serves both orders).
      intensity: ``(bgr, frame) -> (h', w')``: a frame's working-size intensity on its
        canvas (frame 0's motion reference is the next frame's).
      init: ``(key, params, features, box) -> state``: the target models and
        the particle cloud of frame 0; its key is ``fold_in(key, 0)``; ``box``
        is OpenCV's 0-based ``(x, y, w, h)``.
      step: ``(key, params, state, features) -> (state, info, summary)``: one
        frame on its features; its key is ``fold_in(key, state.t + 1)``;
        ``summary`` is ``(6,)`` float32 ``(x, y, w, h, confidence, lost)``
        with the box in OpenCV's 0-based pixels (the one transfer to the host
        per frame).

    The frame's features and the particle step are two programs, dispatched
    back to back without a host sync: XLA's CPU backend ran the two fused into
    one program 1.3-1.5x slower (experiments/bench_latency.py measures both).
    """

    features: Callable
    intensity: Callable
    init: Callable
    step: Callable


def _rgb(bgr, frame):
    return jnp.where(bgr, frame[..., ::-1], frame)


@functools.lru_cache(maxsize=32)
def programs(config: TrackerConfig, frame_hw: tuple[int, int]) -> Programs:
    """The jitted :class:`Programs` of ``config`` for ``(H, W)`` frames (cached per process).

    Args:
      config: static :class:`~jaxsal.config.TrackerConfig`.
      frame_hw: ``(H, W)`` of the frames.
    """
    k = kernel.build(config, frame_hw)

    def features(params, bgr, frame, prev_intensity):
        return jax.tree_util.tree_map(lambda a: a[0], k.features(params, _rgb(bgr, frame)[None], prev_intensity))

    def intensity(bgr, frame):
        return k.intensity(_rgb(bgr, frame))

    init, step = _state_programs(config)
    return Programs(features=jax.jit(features), intensity=jax.jit(intensity), init=init, step=step)


def _init_fn(config, key, params, feats, box):
    k = kernel.build(config, None)
    return k.init(jax.random.fold_in(key, jnp.uint32(0)), params, feats, cv_to_xywh(box))


def _step_fn(config, key, params, state, feats):
    k = kernel.build(config, None)
    key_t = jax.random.fold_in(key, (state.t + 1).astype(jnp.uint32))
    state, info = k.step(key_t, params, state, feats)
    summary = jnp.concatenate([xywh_to_cv(info.box), info.confidence[None], info.lost.astype(jnp.float32)[None]])
    return state, info, summary


# jitted once per config (their shapes come from the features' canvases, so every frame size with the
# same canvas shares their compiled programs), and kept in the store of exported programs while it is
# on (jaxsal.exported; `jaxsal trax` turns it on with the compilation cache: a new VOT process per
# sequence reads them instead of tracing them)
_init = exported.stored(_init_fn, static_argnums=(0,))
_step = exported.stored(_step_fn, static_argnums=(0,))


@functools.lru_cache(maxsize=32)
def _state_programs(config: TrackerConfig):
    """``init`` and ``step`` of ``config``."""
    return functools.partial(_init, config), functools.partial(_step, config)


def _check_cv_box(box, height: int, width: int) -> np.ndarray:
    """OpenCV's 0-based ``(x, y, w, h)`` as ``(4,)`` float64, or a ``ValueError`` naming the problem."""
    try:
        b = np.asarray(box, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"box must be 4 numbers (x, y, w, h), got {box!r}") from None
    return check_box(b, height, width, origin=0)


class Tracker:
    """A ``cv2.Tracker``-like object: ``init(frame, box)``, then ``ok, box = update(frame)``.

    Args:
      mode: a preset name of :data:`jaxsal.presets.PRESETS` (default ``"full"``).
      seed: the tracker's random seed; the boxes equal those of
        ``jaxsal.track(jax.random.key(seed), config, params, frames, box)``
        up to float round-off (a compiled scan and a compiled step may fuse
        differently).
      rgb: the frames are RGB instead of OpenCV's BGR.
      **overrides: :class:`~jaxsal.config.TrackerConfig` fields
        (``n_particles=256``) and :class:`~jaxsal.params.TrackerParams` fields
        (``lam=20.0``), as for :func:`jaxsal.presets.preset`.

    Raises:
      ValueError: an unknown preset or field, or a parameter value that
        :func:`jaxsal.params.param_problems` rejects (named).

    Attributes:
      config: the :class:`~jaxsal.config.TrackerConfig`.
      params: the checked :class:`~jaxsal.params.TrackerParams` (float32 arrays).
    """

    def __init__(self, mode: str = "full", *, seed: int = 0, rgb: bool = False, **overrides):
        config, params = preset(mode, **overrides)
        self.config: TrackerConfig = config
        self.params: TrackerParams = check_params(params)
        self.mode = mode
        self._bgr = not rgb
        self._order = jnp.asarray(self._bgr)  # traced: BGR and RGB trackers share the compiled programs
        self._key = jax.random.key(int(seed))
        self._programs: Programs | None = None
        self._hw: tuple[int, int] | None = None
        self._pending: tuple[jax.Array, jax.Array] | None = None  # frame 0 and its box, until the first update
        self._state: TrackerState | None = None
        self._info: Info | None = None
        self._summary: np.ndarray | None = None

    def __repr__(self) -> str:
        size = "not initialised" if self._hw is None else f"{self._hw[1]}x{self._hw[0]}"
        return f"jaxsal.Tracker(mode={self.mode!r}, n_particles={self.config.n_particles}, {size})"

    # ------------------------------------------------------------------ checks
    def _frame(self, frame: ArrayLike, what: str) -> np.ndarray:
        a = np.asarray(frame)
        if a.ndim != 3 or a.shape[2] != 3 or min(a.shape) < 1:
            raise ValueError(f"{what} must be an (H, W, 3) {'BGR' if self._bgr else 'RGB'} image, got shape {a.shape} "
                             "(convert grayscale or BGRA frames with cv2.cvtColor)")
        if a.dtype != np.uint8:
            raise TypeError(f"{what} must be uint8, got {a.dtype}")
        return a

    # ------------------------------------------------------------------ the OpenCV interface
    def init(self, frame: ArrayLike, box: ArrayLike) -> None:
        """Start tracking the target in ``box`` of ``frame`` (re-initialises a running tracker).

        Args:
          frame: ``(H, W, 3)`` uint8 frame (BGR unless ``rgb=True``); any size:
            a new size compiles the programs once.
          box: OpenCV's ``(x, y, w, h)``, 0-based pixels, positive size,
            overlapping the frame.

        Raises:
          ValueError / TypeError: a bad frame or box (named).
        """
        a = self._frame(frame, "frame")
        b = _check_cv_box(box, a.shape[0], a.shape[1])
        self._hw = (int(a.shape[0]), int(a.shape[1]))
        program_memory.relieve()  # a new target: drop old programs if the process is near its mapping limit
        self._programs = programs(self.config, self._hw)
        self._pending = (jnp.array(a), jnp.asarray(b, jnp.float32))  # a copy: the caller may reuse its buffer
        self._state, self._info = None, None
        self._summary = np.concatenate([b, [1.0, 0.0]]).astype(np.float32)

    def update(self, frame: ArrayLike) -> tuple[bool, tuple[float, float, float, float]]:
        """Track the next frame.

        Args:
          frame: ``(H, W, 3)`` uint8 frame of the size ``init`` saw.

        Returns:
          ``(ok, (x, y, w, h))``: ``ok`` is ``not info.lost``; the box is
          OpenCV's 0-based ``(x, y, w, h)`` as Python floats.

        Raises:
          RuntimeError: ``init`` was not called. ValueError / TypeError: a bad frame.
        """
        if self._programs is None:
            raise RuntimeError("call init(frame, box) before update(frame)")
        a = self._frame(frame, "frame")
        if a.shape[:2] != self._hw:
            raise ValueError(f"frame is {a.shape[1]}x{a.shape[0]}, but init saw {self._hw[1]}x{self._hw[0]}: "
                             "call init again for a new frame size")
        p = self._programs
        if self._pending is not None:
            first, box = self._pending
            # the motion reference placed as the state's later ones are (init's output), so the
            # features program serves both calls (jaxsal.exported.like_outputs)
            prev = exported.like_outputs(p.intensity(self._order, a))
            feats0 = p.features(self.params, self._order, first, prev)
            self._state = p.init(self._key, self.params, feats0, box)
            self._pending = None
        # The NumPy frame goes to the compiled program as it is: the call's own argument conversion
        # is 3x faster than a separate jax.device_put (44 vs 122 us for 640x360, more on a loaded
        # machine: experiments/bench_latency.py's `to_device` row). JAX's CPU backend reads an
        # aligned NumPy buffer in place and runs asynchronously, so the caller may refill the buffer
        # only because `update` returns after the step, which needs these features, is done.
        # Dispatched without waiting: the step queues behind the features on the device.
        feats = p.features(self.params, self._order, a, self._state.prev_intensity)
        self._state, self._info, summary = p.step(self._key, self.params, self._state, feats)
        s = np.asarray(summary)  # the one wait and transfer of the call: 24 bytes
        self._summary = s
        return not bool(s[5]), (float(s[0]), float(s[1]), float(s[2]), float(s[3]))

    # ------------------------------------------------------------------ what else a caller may want
    @property
    def confidence(self) -> float:
        """The last frame's confidence in ``[0, 1]`` (1 right after ``init``)."""
        if self._summary is None:
            raise RuntimeError("call init(frame, box) first")
        return float(self._summary[4])

    @property
    def box(self) -> tuple[float, float, float, float]:
        """The last box, OpenCV's 0-based ``(x, y, w, h)`` (the given box right after ``init``)."""
        if self._summary is None:
            raise RuntimeError("call init(frame, box) first")
        return tuple(float(v) for v in self._summary[:4])

    @property
    def info(self) -> Info | None:
        """The last frame's :class:`~jaxsal.state.Info` as NumPy arrays (its ``box`` is
        OTB's 1-based ``(x, y, w, h)``, as everywhere in jaxsal); ``None`` before the
        first ``update``."""
        if self._info is None:
            return None
        return jax.tree_util.tree_map(np.asarray, self._info)

    @property
    def state(self) -> TrackerState | None:
        """The carried :class:`~jaxsal.state.TrackerState` (``None`` before the first ``update``)."""
        return self._state

    @property
    def frame_size(self) -> tuple[int, int] | None:
        """``(H, W)`` of the frames since the last ``init``, or ``None``."""
        return self._hw
