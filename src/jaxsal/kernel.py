"""The traceable tracker kernel (paper §3, eqs. 2 and 10): pure ``features``, ``init``, ``step``.

:func:`build` returns a :class:`Kernel` of pure functions for one static
:class:`~jaxsal.config.TrackerConfig` and frame size, in the manner of
blackjax's kernels: nothing in them checks values or converts to NumPy, so
users ``jit``, ``vmap`` (over particles' owners: targets, parameter settings,
sequences of one size) and ``lax.scan`` them freely, and ``jax.grad`` reaches
every float parameter. The checked convenience wrappers
(:func:`jaxsal.tracker.track` and friends) are built on it.

* ``features(params, frames, prev_intensity=None) -> Features`` for ``(T, H, W, 3)``
  frames at once: the HSI bin map (eq. 3), the colour / intensity / motion PFT
  saliency maps (eqs. 6-8). Motion of frame ``t`` is taken against frame
  ``t - 1``, of the first against ``prev_intensity`` (none when ``None``). They
  depend on the parameters only through :data:`jaxsal.params.FEATURE_PARAMS`.
  The maps lie on canvases (:func:`canvas`) and the features carry the frame's
  size as data (``Features.frame_hw``), so ``init``, ``step`` and ``scan`` compile
  once for every frame size of a bucket (:func:`crop` cuts the maps back).
* ``intensity(frame) -> (h', w')``: a frame's working-size intensity on its canvas,
  the motion reference of the frame after it (``init`` takes frame 0's motion from
  ``|I_1 - I_0|`` when frame 1 is known).
* ``init(key, params, features, box) -> TrackerState``: target models from the
  OTB ``(x, y, w, h)`` box (1-based) on one frame's features, particles around it (§3 (1)).
* ``step(key, params, state, features) -> (TrackerState, Info)``: one frame.
* ``scan(keys, params, state, features, valid=None) -> (TrackerState, Info)``:
  ``step`` under ``lax.scan`` over ``T`` frames (``keys`` ``(T,)``); steps with
  ``valid = False`` leave the state unchanged (padding).

Per frame (``step``), in the paper's §3 numbering:

(2) eq. 2 dynamics on ``(cx, cy, log w, log h)`` (:func:`jaxsal.particle.propagate`),
    centres clipped into the frame, sides to ``[4 px, 1.5 x frame]``;
(3), (5) every particle's box is scored by :func:`jaxsal.appearance.score_boxes`:
    colour histograms (eq. 5) on the bin map, saliency histograms ``H_s`` on the
    fused map (eq. 9), Bhattacharyya distances to the target models, eq. 10 with
    ``alpha_t = mean(rho_c) / (mean(rho_c) + mean(rho_s))`` (``likelihood="fused"``;
    0 for ``"color"``, 1 for ``"saliency"``), a background-ring factor
    ``exp(-lam_ring BC(ring, q_c))`` (not in the paper: a box that is too small
    has target colours around it; ``lam_ring = 0`` turns it off) and, with an
    ASVM (``svm_budget > 0``), ``svm_weight`` times its decision value; the
    scores are added to the log-weights and normalised with logsumexp;
(4) with ``redetect_candidates > 0`` and the last confidence below
    ``redetect_below``, boxes on the strongest saliency peaks
    (:mod:`jaxsal.redetect`) are scored the same way and replace the weakest
    particles when they score higher than those and beat the best particle by
    ``redetect_margin`` (verification); the estimate is the weighted mean of
    the particle states (position arithmetically, width and height
    geometrically, i.e. in log space); the target models are blended towards
    the estimate's histograms with rate ``update_rate`` only when the estimate
    matches well (``rho_c <= update_max_rho`` and not lost), so an occluder
    does not overwrite them;
(6) the ASVM learns from 2 positive and 10 negative boxes around the estimate
    when the confidence is at least ``learn_min_conf`` (Algorithm 2: add,
    warm-started SMO updates, r counters and the l-round decrement);
(7) systematic resampling when ``ESS < resample_ess * N`` keeps the
    high-weight particles.

Beyond the paper, with ``scale_steps > 0``, an explicit scale search after the
estimate (:func:`jaxsal.appearance.scale_search`) moves the estimate's size and
the cloud's sizes towards the best of a few scales, by ``scale_rate``; with
``dsst_scales > 0``, a discriminative scale filter (DSST, :mod:`jaxsal.scale_filter`)
learned on the estimate's intensity at ``dsst_scales`` sizes moves them the same way.

``confidence`` is eq. 10's likelihood at the estimate,
``(1 - alpha) exp(-lam rho_c^2) + alpha exp(-lam_s rho_s^2)`` in ``[0, 1]``;
with an ASVM and / or a correlation template it is the geometric mean of that,
``sigmoid(2 f(x_est))`` and the template's response at the estimate.
``lost`` is ``confidence < lost_below``.

Example:
    >>> import jax
    >>> from jaxsal import kernel, presets, synthetic
    >>> clip = synthetic.synthetic_clip(n_frames=5, height=48, width=64)
    >>> config, params = presets.preset("color", n_particles=16)
    >>> k = kernel.build(config, clip.frames.shape[1:3])
    >>> feats = jax.jit(k.features)(params, clip.frames)
    >>> first = jax.tree_util.tree_map(lambda a: a[0], feats)
    >>> state = jax.jit(k.init)(jax.random.key(0), params, first, clip.boxes[0])
    >>> rest = jax.tree_util.tree_map(lambda a: a[1:], feats)
    >>> state, info = jax.jit(k.scan)(jax.random.split(jax.random.key(1), 4), params, state, rest)
    >>> info.box.shape
    (4, 4)
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike

from jaxsal import appearance, particle, redetect, svm
from jaxsal.boxes import cxcywh_to_xywh, xywh_to_cxcywh
from jaxsal.color import channel_mean, rgb_bin_indices, to_float_image
from jaxsal.config import SVM_NEGATIVES, SVM_POSITIVES, TrackerConfig
from jaxsal.gradient import orientation_bins
from jaxsal.params import TrackerParams
from jaxsal.saliency import downsample, saliency_components, working_factor, working_shape
from jaxsal.state import Features, Info, TrackerState

__all__ = ["Kernel", "build", "canvas", "canvas_side", "map_shapes", "crop", "bin_dtype", "initial_info"]


class Kernel(NamedTuple):
    """The pure functions of one tracker for frames of one size (``features``, ``intensity``) and of
    every size of its bucket (``init``, ``step``, ``scan``; see the module docstring)."""

    config: TrackerConfig
    frame_hw: tuple[int, int] | None
    features: Callable[..., Features]
    intensity: Callable[[ArrayLike], jax.Array]
    init: Callable[..., TrackerState]
    step: Callable[..., tuple[TrackerState, Info]]
    scan: Callable[..., tuple[TrackerState, Info]]


def build(config: TrackerConfig, frame_hw: tuple[int, int] | None, *, pad: bool = True) -> Kernel:
    """The :class:`Kernel` of ``config`` for ``(H, W)`` frames.

    Args:
      config: static :class:`~jaxsal.config.TrackerConfig`.
      frame_hw: ``(H, W)`` of the frames, static: the shapes of ``features`` and
        ``intensity``. ``init``, ``step`` and ``scan`` take the frame's size from the
        features (``Features.frame_hw``, traced) and their shapes from the features'
        canvases, so one compiled step serves every frame size with the same canvas
        (:func:`canvas`); ``None`` builds a kernel for those three alone.
      pad: lay the maps on :func:`canvas` (default); ``False``: maps of exactly
        the frame's size (a compiled step per frame size; the same results).

    Returns:
      :class:`Kernel`; its functions take ``params`` as an explicit argument so
      that they vmap and differentiate over it.
    """
    if not isinstance(config, TrackerConfig):
        raise TypeError(f"config must be a TrackerConfig, got {type(config).__name__}")
    if frame_hw is not None:
        frame_hw = (int(frame_hw[0]), int(frame_hw[1]))
        if min(frame_hw) < 1:
            raise ValueError(f"frame_hw must be positive, got {frame_hw}")
    return Kernel(
        config=config,
        frame_hw=frame_hw,
        features=functools.partial(_features, config, frame_hw, pad),
        intensity=functools.partial(_intensity, config, frame_hw, pad),
        init=functools.partial(_init, config),
        step=functools.partial(_step, config),
        scan=functools.partial(_scan, config),
    )


# --------------------------------------------------------------------------- canvases


def canvas_side(n: int) -> int:
    """The canvas side of a map side ``n``: the smallest ``a * 2^e >= n`` with ``a`` in
    ``{4, 5, 6, 7}`` (a quarter octave: at most 25 % more, ~10 % on average); 4 below 4."""
    n = int(n)
    if n <= 4:
        return 4
    e = (n - 1).bit_length() - 3  # 2^(e + 2) < n <= 2^(e + 3)
    return next(a << e for a in (4, 5, 6, 7, 8) if a << e >= n)


def map_shapes(config: TrackerConfig, frame_hw: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int]]:
    """``((Hc, Wc), (h, w))``: the sizes of ``(H, W)`` frames' colour-resolution maps (bins, gradients,
    the template's intensity) and working-size saliency maps."""
    height, width = int(frame_hw[0]), int(frame_hw[1])
    k = appearance.color_factor(config, height, width)
    return (-(-height // k), -(-width // k)), working_shape(height, width, config.long_side)


def canvas(config: TrackerConfig, frame_hw: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int]]:
    """The canvases of ``(H, W)`` frames' maps, ``((Hc', Wc'), (h', w'))``: the frames whose sides
    round up to the same :func:`canvas_side` form a bucket, and each canvas is the largest map of
    its kind (colour resolution, working size) that any frame of the bucket has, so that every
    frame of the bucket fits. Frames of one bucket share their compiled ``init`` and ``step``:
    e.g. 624x352, 640x360 and 640x384 (colour 384x640, saliency 77x128 at the default
    ``long_side``)."""
    height, width = int(frame_hw[0]), int(frame_hw[1])
    return _canvases(config.long_side, config.color_long_side, canvas_side(height), canvas_side(width))


def _bucket(side: int) -> np.ndarray:
    """The map sides ``n`` with ``canvas_side(n) == side``."""
    lo = side
    while lo > 1 and canvas_side(lo - 1) == side:
        lo -= 1
    return np.arange(lo, side + 1)


@functools.lru_cache(maxsize=1024)
def _canvases(long_side: int, color_long_side: int, hb: int, wb: int):
    ceil = lambda a, b: -(-a // b)
    hs = _bucket(hb)
    col, sal = [0, 0], [0, 0]
    for w in _bucket(wb):  # every frame (h, w) of the bucket, a column of heights at a time
        long = np.maximum(hs, w)
        for out, k in ((sal, np.maximum(1, ceil(long, long_side))),
                       (col, np.maximum(1, ceil(long, color_long_side)) if color_long_side > 0 else np.ones_like(hs))):
            out[0] = max(out[0], int(ceil(hs, k).max()))
            out[1] = max(out[1], int(ceil(w, k).max()))
    return (col[0], col[1]), (sal[0], sal[1])


def crop(config: TrackerConfig, frame_hw: tuple[int, int], features: Features) -> Features:
    """``features`` of ``(H, W)`` frames with every map cut from its canvas to exactly its size
    (the top-left corners), with or without a leading frame axis: for looking at the maps, or
    for code that wants them unpadded; ``init`` and ``step`` take either."""
    (hc, wc), (h, w) = map_shapes(config, frame_hw)
    cut = lambda x, a, b: None if x is None else x[..., :a, :b]
    f = features
    return f._replace(bins=cut(f.bins, hc, wc), saliency=cut(f.saliency, h, w), intensity=cut(f.intensity, h, w),
                      orientation=cut(f.orientation, hc, wc), magnitude=cut(f.magnitude, hc, wc),
                      gray=cut(f.gray, hc, wc))


def _on_canvas(x: jax.Array, hw: tuple[int, int]) -> jax.Array:
    """``x`` (``(..., h, w)``) in the top-left corner of zeros of ``(..., H', W')``."""
    pad = [(0, 0)] * (x.ndim - 2) + [(0, hw[0] - x.shape[-2]), (0, hw[1] - x.shape[-1])]
    return jnp.pad(x, pad) if any(p[1] for p in pad) else x


# --------------------------------------------------------------------------- features


def bin_dtype(n_bins: int) -> jnp.dtype:
    """The narrowest unsigned integer type that holds bin indices ``[0, n_bins)``: the
    full-resolution bin maps are stored in it (``uint8`` for the default 256 colour
    bins), a quarter of the memory of ``int32`` for the features program to write,
    a chunk of frames to hold and the step's per-sample gathers to read; the
    histograms widen each gathered index to ``int32``, so the results are the same."""
    return jnp.dtype(jnp.uint8) if n_bins <= 256 else jnp.dtype(jnp.uint16) if n_bins <= 65536 else jnp.dtype(jnp.int32)


def _color_maps(config: TrackerConfig, frame: jax.Array):
    """HSI bin map and, with the shape cue, gradient orientation bins and magnitudes, at the colour resolution."""
    k = appearance.color_factor(config, frame.shape[0], frame.shape[1])
    rgb = downsample(frame, k) if k > 1 else frame
    bins = rgb_bin_indices(rgb, config.color_bins).astype(bin_dtype(config.n_color))
    gray = channel_mean(to_float_image(rgb)) if (config.gradient_bins or config.cf_size or config.dsst_scales) else None
    ori = mag = None
    if config.gradient_bins:
        ori, mag = orientation_bins(gray, config.gradient_bins)
        ori = ori.astype(bin_dtype(config.gradient_bins))
    return bins, ori, mag, (gray if (config.cf_size or config.dsst_scales) else None)


def _shapes(config, frame_hw, pad, frames_hw):
    if frame_hw is None:
        raise ValueError("this kernel was built without a frame size (frame_hw=None): it has no features")
    if tuple(frames_hw) != frame_hw:
        raise ValueError(f"frames of {frames_hw[0]}x{frames_hw[1]} given to a kernel built for {frame_hw[0]}x{frame_hw[1]}")
    return canvas(config, frame_hw) if pad else map_shapes(config, frame_hw)


def _features(config: TrackerConfig, frame_hw, pad: bool, params: TrackerParams, frames: ArrayLike,
              prev_intensity: ArrayLike | None = None) -> Features:
    frames = jnp.asarray(frames)
    color_hw, sal_hw = _shapes(config, frame_hw, pad, frames.shape[1:3])
    h, w = working_shape(frame_hw[0], frame_hw[1], config.long_side)
    if prev_intensity is not None:  # the last frame's features.intensity (a canvas) or the map itself
        prev_intensity = jnp.asarray(prev_intensity)
        if tuple(prev_intensity.shape[-2:]) not in ((h, w), tuple(sal_hw)):
            raise ValueError(f"prev_intensity of shape {tuple(prev_intensity.shape[-2:])} is neither the {h}x{w} working "
                             f"map of {frame_hw[0]}x{frame_hw[1]} frames nor its {sal_hw[0]}x{sal_hw[1]} canvas "
                             "(a state from frames of another size?)")
        prev_intensity = prev_intensity[..., :h, :w]
    bins, ori, mag, gray = jax.vmap(functools.partial(_color_maps, config))(frames)
    comps, inten = saliency_components(frames, prev_intensity, params.pft_sigma, config.long_side)
    on = lambda x, hw: None if x is None else _on_canvas(x, hw)
    hw = jnp.broadcast_to(jnp.asarray(frame_hw, jnp.int32), (frames.shape[0], 2))
    return Features(on(bins, color_hw), on(comps, sal_hw), on(inten, sal_hw), on(ori, color_hw), on(mag, color_hw),
                    on(gray, color_hw), hw)


def _intensity(config: TrackerConfig, frame_hw, pad: bool, frame: ArrayLike) -> jax.Array:
    frame = jnp.asarray(frame)
    _, sal_hw = _shapes(config, frame_hw, pad, frame.shape[:2])
    k = working_factor(frame.shape[0], frame.shape[1], config.long_side)
    return _on_canvas(jnp.mean(downsample(frame, k), axis=-1), sal_hw)


# --------------------------------------------------------------------------- init and step


def _svm_boxes(box: jax.Array, neg_distance: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The frame's ASVM training boxes around ``box``: ``(n, 4)`` and labels ``(n,)`` (±1)."""
    rel = jnp.asarray(SVM_POSITIVES + SVM_NEGATIVES, jnp.float32)
    npos = len(SVM_POSITIVES)
    shift = jnp.where(jnp.arange(rel.shape[0]) >= npos, neg_distance, 1.0)[:, None] * rel[:, :2]
    centres = box[None, :2] + shift * box[None, 2:]
    sizes = box[None, 2:] * rel[:, 2:3]
    labels = jnp.where(jnp.arange(rel.shape[0]) < npos, 1.0, -1.0)
    return jnp.concatenate([centres, sizes], axis=-1), labels


def _learn(config, params, maps, svm_state, box, learn, n_iter, feats: appearance.BoxFeatures | None = None):
    """§3 (6): add this frame's samples around ``box`` (if ``learn``), retrain, Step 3 bookkeeping.

    ``feats``: the :class:`~jaxsal.appearance.BoxFeatures` of ``_svm_boxes(box, ...)`` where the
    caller has them (the step scores them in one batch with the estimate); computed here otherwise."""
    sp = appearance.svm_params(params)
    boxes, labels = _svm_boxes(box, params.neg_distance)
    if feats is None:
        feats = appearance.box_features(config, maps, boxes)
    inside = jnp.sum(feats.color, axis=-1) > 0  # samples wholly outside the frame teach nothing
    mask = inside & learn
    new = svm.add_samples(svm_state, appearance.svm_features(feats, params, appearance.grad_floor(config)), labels, sp, kernel="rbf", mask=mask)
    new = svm.fit_steps(new, sp, kernel="rbf", n_iter=n_iter)
    new = svm.prune(new, sp)
    # Nothing learned this frame: keep the buffer as it was (Step 3 counts rounds of training).
    return jax.tree_util.tree_map(lambda a, b: jnp.where(jnp.any(mask), a, b), new, svm_state)


def _frame_hw(config: TrackerConfig, features: Features):
    """The frame's ``(H, W)``: ``features.frame_hw``, or for features made without it (by hand, exact-size
    maps) the bin map's shape, which is the frame's when the colour maps are at full resolution."""
    if features.frame_hw is not None:
        return features.frame_hw
    if config.color_long_side > 0:
        raise ValueError("features without frame_hw and colour maps below full resolution (color_long_side > 0): "
                         "the frame's size is unknown; make them with the kernel's features")
    return jnp.asarray(features.bins.shape[-2:], jnp.int32)


def _init(config: TrackerConfig, key: jax.Array, params: TrackerParams, features: Features, box: ArrayLike) -> TrackerState:
    box_c = xywh_to_cxcywh(box)
    frame_hw = _frame_hw(config, features)
    maps = appearance.frame_maps(config, params, features, frame_hw)
    models = appearance.initial_template(config, params, maps, appearance.initial_models(config, maps, box_c), box_c)
    x0 = jnp.broadcast_to(particle.states_from_boxes(box_c), (config.n_particles, 4))
    x = particle.propagate(
        key, x0, x0,
        sigma_pos=params.sigma_pos * params.init_spread,
        sigma_scale=params.sigma_scale * params.init_spread,
        sigma_aspect=params.sigma_aspect * params.init_spread,
        velocity=0.0,
    )
    x = particle.clip_states(x, frame_hw[0], frame_hw[1])
    n = config.n_particles
    svm_state = None
    if config.svm_budget:
        svm_state = svm.init(config.svm_budget, config.feature_dim)
        svm_state = _learn(config, params, maps, svm_state, box_c, jnp.bool_(True), 4 * config.svm_iters)
    return TrackerState(
        particles=x,
        prev_particles=x,
        log_weights=jnp.full((n,), -jnp.log(jnp.float32(n))),
        models=models,
        box=box_c,
        prev_intensity=features.intensity,
        confidence=jnp.float32(1.0),
        svm=svm_state,
        t=jnp.zeros((), jnp.int32),
    )


def _confidence(config: TrackerConfig, params: TrackerParams, est: appearance.Scores, alpha, with_svm: bool) -> jax.Array:
    """Confidence in [0, 1]: the geometric mean of eq. 10's likelihood at the estimate and,
    where the config has them, the ASVM's ``sigmoid(2 f(x_est))`` and the correlation
    template's response at the estimate (clipped to ``[0, 1]``; a learned template answers
    about 1 on the target it learned and near 0 elsewhere)."""
    parts = [particle.likelihood(est.rho_color, est.rho_saliency, alpha, params.lam, params.lam if config.single_lambda else params.lam_saliency)]
    if with_svm:
        parts.append(jax.nn.log_sigmoid(2.0 * est.svm_score))
    if config.cf_size:
        parts.append(jnp.log(jnp.clip(est.cf_response, 1e-4, 1.0)))
    return jnp.exp(sum(parts) / len(parts))


def _step(config: TrackerConfig, key: jax.Array, params: TrackerParams, state: TrackerState, features: Features):
    k_dyn, k_res = jax.random.split(key)
    frame_hw = _frame_hw(config, features)
    height, width = frame_hw[0], frame_hw[1]
    maps = appearance.frame_maps(config, params, features, frame_hw)

    # (2) eq. 2 dynamics
    x = particle.propagate(
        k_dyn, state.particles, state.prev_particles,
        sigma_pos=params.sigma_pos, sigma_scale=params.sigma_scale,
        sigma_aspect=params.sigma_aspect, velocity=params.velocity,
    )
    x = particle.clip_states(x, height, width)
    x_prev = state.particles

    # (3), (5) eq. 10 (+ ring, + ASVM) weights of the particles; with re-detection (4), the candidates
    # on the saliency peaks are scored in the same batch (one pass of each histogram), at the particles' alpha.
    n = config.n_particles
    cf = appearance.correlation_response(config, params, maps, state.models, state.box)
    boxes = particle.boxes_from_states(x)
    if config.redetect_candidates:
        cand, valid = redetect.candidate_boxes(maps.saliency, config.redetect_candidates, maps.saliency_factor, state.box[2:],
                                               maps.saliency_hw)
        boxes = jnp.concatenate([boxes, cand])
    else:
        # One more box, the last estimate (its score unused), so that XLA:CPU computes the particles' boxes
        # once: alone, they were fused into the index computation of every histogram sample (~840 a box), the
        # propagation recomputed per sample. `fused`, N = 256, DragonBaby: the scan 1.94 against 2.79 ms a
        # frame, `color` 1.80 against 2.28 (in-process, alternating); boxes bit for bit the same.
        boxes = jnp.concatenate([boxes, state.box[None]])
    scores, alpha = appearance.score_boxes(config, params, maps, boxes, state.models, state.svm, cf=cf, alpha_from=n)
    log_w = state.log_weights + scores.loglik[:n]
    injected = jnp.zeros((n,), bool)

    # (4) salient regions replace the weakest particles
    if config.redetect_candidates:
        k = config.redetect_candidates
        prior = jax.nn.logsumexp(state.log_weights) - jnp.log(jnp.float32(n))
        cand_ll = prior + scores.loglik[n:]
        verified = cand_ll > jnp.max(log_w) + params.redetect_margin  # beats the best particle by the margin
        cand_lw = jnp.where(valid & verified & (state.confidence < params.redetect_below), cand_ll, -jnp.inf)
        _, weakest = lax.top_k(-log_w, k)
        take = cand_lw > log_w[weakest]
        slots = jnp.where(take, weakest, n)  # out of range: dropped
        cstates = particle.clip_states(particle.states_from_boxes(cand), height, width)
        x = x.at[slots].set(cstates, mode="drop")
        x_prev = x_prev.at[slots].set(cstates, mode="drop")  # a jump has no velocity
        log_w = log_w.at[slots].set(cand_lw, mode="drop")
        injected = injected.at[slots].set(True, mode="drop")

    log_w = particle.normalise(log_w)
    est = particle.estimate(x, log_w)
    redetected = jnp.sum(jnp.where(injected, jnp.exp(log_w), 0.0)) > 0.5

    # A scale estimator (the config allows one): the estimate and the cloud move towards its best scale,
    # the explicit search's best-scoring one or the peak of the scale filter's (DSST) response.
    if config.scale_steps or config.dsst_scales:
        if config.scale_steps:
            best, _ = appearance.scale_search(config, params, maps, est, state.models, state.svm, alpha)
        else:
            best = appearance.dsst_scale(config, params, maps, state.models, est)
        shift = jnp.clip(params.scale_rate, 0.0, 1.0) * jnp.log(best)
        est = jnp.concatenate([est[:2], est[2:] * jnp.exp(shift)])
        x = x.at[:, 2:].add(shift)

    # Models and confidence at the estimate; with an ASVM, its 12 learning boxes around the estimate
    # are scored in the same batch (one pass of each histogram).
    est_boxes = est[None]
    if state.svm is not None:
        est_boxes = jnp.concatenate([est_boxes, _svm_boxes(est, params.neg_distance)[0]])
    scored, _ = appearance.score_boxes(config, params, maps, est_boxes, state.models, state.svm, alpha, cf=cf)
    es = jax.tree_util.tree_map(lambda a: a[0], scored)
    confidence = _confidence(config, params, es, alpha, state.svm is not None)
    tracking = confidence >= params.lost_below
    good = (es.rho_color <= params.update_max_rho) & tracking
    models = appearance.update_models(config, params, maps, state.models, es.features, est, good, tracking)

    # (6) the ASVM learns from this frame when it is confident
    svm_state, learned = state.svm, jnp.bool_(False)
    if state.svm is not None:
        learned = confidence >= params.learn_min_conf
        learn_feats = jax.tree_util.tree_map(lambda a: a[1:], scored.features)
        svm_state = _learn(config, params, maps, state.svm, est, learned, config.svm_iters, learn_feats)

    # (7) keep high-weight particles: systematic resampling when the ESS is low
    n_eff = particle.ess(log_w)
    do_res = n_eff < params.resample_ess * config.n_particles
    idx = particle.systematic_resample(k_res, log_w)
    x_new = jnp.where(do_res, x[idx], x)
    prev_new = jnp.where(do_res, x_prev[idx], x_prev)
    uniform = jnp.full_like(log_w, -jnp.log(jnp.float32(config.n_particles)))
    log_w_new = jnp.where(do_res, uniform, log_w)

    new_state = TrackerState(
        particles=x_new,
        prev_particles=prev_new,
        log_weights=log_w_new,
        models=models,
        box=est,
        prev_intensity=features.intensity,
        confidence=confidence,
        svm=svm_state,
        t=state.t + 1,
    )
    info = Info(
        box=cxcywh_to_xywh(est),
        confidence=confidence,
        lost=confidence < params.lost_below,
        ess=n_eff,
        alpha=jnp.asarray(alpha, jnp.float32),
        rho_color=es.rho_color,
        rho_saliency=es.rho_saliency,
        rho_gradient=es.rho_gradient,
        contrast=es.contrast,
        cf_response=es.cf_response,
        updated=good,
        svm_score=es.svm_score,
        learned=learned,
        redetected=redetected,
    )
    if config.record_particles:  # the cloud whose weighted mean is ``est``: before resampling
        info = info._replace(particles=particle.boxes_from_states(x), particle_weights=jnp.exp(log_w))
    return new_state, info


def _scan(config: TrackerConfig, keys: jax.Array, params: TrackerParams, state: TrackerState,
          features: Features, valid: ArrayLike | None = None):
    n = keys.shape[0]
    ok = jnp.ones((n,), bool) if valid is None else jnp.asarray(valid, bool)

    def body(s, inp):
        k, f, v = inp
        s2, info = _step(config, k, params, s, f)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(v, a, b), s2, s), info

    return lax.scan(body, state, (keys, features, ok))


def initial_info(config: TrackerConfig, state: TrackerState) -> Info:
    """Frame 0's :class:`Info` from the state :func:`Kernel.init` returned: its box,
    confidence 1; with ``config.record_particles`` the initial cloud. Traceable."""
    f = lambda v, dt=jnp.float32: jnp.asarray(v, dt)
    info = Info(
        box=cxcywh_to_xywh(state.box), confidence=f(1.0), lost=f(False, bool), ess=f(jnp.nan), alpha=f(jnp.nan),
        rho_color=f(0.0), rho_saliency=f(0.0), rho_gradient=f(0.0), contrast=f(0.0), cf_response=f(0.0),
        updated=f(False, bool), svm_score=f(0.0), learned=f(False, bool),
        redetected=f(False, bool),
    )
    if config.record_particles:
        info = info._replace(particles=particle.boxes_from_states(state.particles), particle_weights=jnp.exp(state.log_weights))
    return info
