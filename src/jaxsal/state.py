"""The arrays a tracker carries and returns: :class:`Features`, :class:`TrackerState`, :class:`Info`.

:class:`Features` are a frame's parameter-free inputs (computed for many
frames at once), :class:`TrackerState` is carried from frame to frame
(through ``lax.scan``), :class:`Info` is returned per frame and never
carried (STYLE.md: diagnostics go in an Info). All are NamedTuples of arrays,
so they are pytrees that jit, vmap and scan.
"""

from __future__ import annotations

from typing import NamedTuple

import jax

from jaxsal.correlation import Template
from jaxsal.scale_filter import ScaleFilter
from jaxsal.svm import SVMState

__all__ = ["Features", "Models", "TrackerState", "Info"]


class TrackerState(NamedTuple):
    """Carried arrays.

    Attributes:
      particles: ``(N, 4)`` states ``(cx, cy, log w, log h)``.
      prev_particles: ``(N, 4)`` states one frame earlier (eq. 2's second order).
      log_weights: ``(N,)`` normalised log-weights.
      models: the target (and background) :class:`Models`.
      box: ``(4,)`` last estimate ``(cx, cy, w, h)``.
      prev_intensity: ``(h', w')`` working-size intensity of the last frame (motion), on its
        canvas (:class:`Features`; :func:`jaxsal.kernel.crop` sizes, or ``[:h, :w]``).
      confidence: ``()`` confidence of the last frame.
      svm: :class:`jaxsal.svm.SVMState` of the ASVM, or ``None`` without one.
      t: ``()`` int32 frame index of the last frame seen.
    """

    particles: jax.Array
    prev_particles: jax.Array
    log_weights: jax.Array
    models: Models
    box: jax.Array
    prev_intensity: jax.Array
    confidence: jax.Array
    svm: SVMState | None
    t: jax.Array


class Features(NamedTuple):
    """Frame-only features (no dependence on ``TrackerParams`` except ``pft_sigma``).

    Every map lies in the top-left corner of a *canvas* at least its size
    (:func:`jaxsal.kernel.canvas`: frame sides rounded up a quarter octave form buckets,
    and a bucket's canvases hold the maps of any of its frames, so that frames of nearby
    sizes give arrays of one shape and share the compiled ``init`` / ``step``); the rest
    of the canvas is 0 and is never read. ``frame_hw`` says where the maps end.

    Attributes:
      bins: ``(Hc', Wc')`` canvas of the ``(Hc, Wc)`` HSI bin map (``Hc = H`` unless
        ``color_long_side``), the narrowest unsigned type that holds the bins
        (:func:`jaxsal.kernel.bin_dtype`: ``uint8`` for 256).
      saliency: ``(3, h', w')`` float32 canvas of ``(S_c, S_I, S_M)`` at the ``(h, w)`` working size.
      intensity: ``(h', w')`` canvas of the working-size intensity (the next frame's motion reference).
      orientation: ``(Hc', Wc')`` gradient orientation bins (``uint8``), or ``None``
        without the shape cue (``TrackerConfig.gradient_bins == 0``).
      magnitude: ``(Hc', Wc')`` float32 gradient magnitudes, or ``None``.
      gray: ``(Hc', Wc')`` float32 intensity for the correlation template and the
        scale filter, or ``None`` without both (``cf_size == dsst_scales == 0``).
      frame_hw: ``(2,)`` int32 ``(H, W)`` of the frame, from which the step derives the
        maps' true sizes and scales (traced: it is data, not shape). ``None`` (features
        built by hand): maps of exactly the frame's size, whose size the step then takes
        from ``bins`` (full-resolution colour maps only, ``color_long_side <= 0``).
    """

    bins: jax.Array
    saliency: jax.Array
    intensity: jax.Array
    orientation: jax.Array | None = None
    magnitude: jax.Array | None = None
    gray: jax.Array | None = None
    frame_hw: jax.Array | None = None


class Models(NamedTuple):
    """What the tracker knows of the target (and its surroundings); ``None`` where a cue is off.

    Attributes:
      color: ``(m,)`` target colour histogram ``q`` (eq. 5).
      saliency: ``(m_s,)`` target saliency histogram ``H_s``.
      cells: ``(c^2, m)`` per-cell colour histograms (``color_cells > 1``).
      background: ``(m,)`` colour histogram of the target's surroundings (``surround > 1``).
      gradient: ``(D,)`` gradient-descriptor template (``gradient_bins > 0``).
      template: the correlation template, a :class:`jaxsal.correlation.Template` (``cf_size > 0``).
      scales: the scale filter, a :class:`jaxsal.scale_filter.ScaleFilter` (``dsst_scales > 0``).
    """

    color: jax.Array
    saliency: jax.Array
    cells: jax.Array | None = None
    background: jax.Array | None = None
    gradient: jax.Array | None = None
    template: Template | None = None
    scales: ScaleFilter | None = None


class Info(NamedTuple):
    """Per-frame outputs.

    Attributes:
      box: ``(4,)`` OTB ``(x, y, w, h)``, 1-based.
      confidence: eq. 10's likelihood at the estimate, in ``[0, 1]``.
      lost: ``confidence < lost_below``.
      ess: effective sample size before resampling.
      alpha: eq. 10's ``alpha_t``.
      rho_color, rho_saliency: Bhattacharyya distances of the estimate to the models.
      rho_gradient: the same for the gradient descriptor (0 without the shape cue).
      contrast: the estimate's discriminative colour score (0 without ``surround``).
      cf_response: the correlation template's response at the estimate (0 without it).
      updated: whether the target models were updated.
      svm_score: ASVM decision value at the estimate (0 without an ASVM).
      learned: whether the ASVM learned from this frame.
      redetected: whether a re-detection candidate carries most of the weight.
      particles: ``None`` unless ``TrackerConfig.record_particles``: the
        ``(N, 4)`` particle boxes ``(cx, cy, w, h)`` (0-based continuous, the
        tracker's internal convention, not OTB's) whose weighted mean is this
        frame's estimate, i.e. after the dynamics, re-detection and weighting
        and before resampling. Frame 0 of :func:`jaxsal.tracker.track` holds
        the initial cloud (whose mean is near, not at, the given box).
      particle_weights: ``None`` unless ``record_particles``: their ``(N,)``
        normalised weights (summing to 1). The estimate is the weighted mean
        of ``(cx, cy, log w, log h)``: ``cx = sum(weights * particles[:, 0])``,
        ``w = exp(sum(weights * log(particles[:, 2])))``.
    """

    box: jax.Array
    confidence: jax.Array
    lost: jax.Array
    ess: jax.Array
    alpha: jax.Array
    rho_color: jax.Array
    rho_saliency: jax.Array
    rho_gradient: jax.Array
    contrast: jax.Array
    cf_response: jax.Array
    updated: jax.Array
    svm_score: jax.Array
    learned: jax.Array
    redetected: jax.Array
    particles: jax.Array | None = None
    particle_weights: jax.Array | None = None
