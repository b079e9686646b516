"""The saliency + colour particle-filter tracker (paper §3, eqs. 2 and 10) as pure JAX.

A tracker is a pair of pure functions over NamedTuple states:

* ``init(key, config, params, frame, box) -> TrackerState``
* ``step(key, config, params, state, frame, features=None) -> (TrackerState, Info)``

and ``track(key, config, params, frames, box)`` runs ``step`` with
``lax.scan`` over the frames, computing the frame-only features (the HSI bin
map, the colour / intensity / motion saliency maps) for chunks of frames at
once with ``vmap`` so memory stays bounded on long sequences.

* :class:`TrackerConfig` holds every shape-setting value and is static
  (hashable; a new config compiles anew).
* :class:`TrackerParams` holds every float knob as a pytree leaf, so a batch
  of parameters (leading axis ``P``) vmaps through :func:`track` without
  recompiling (see :func:`track_batch`). The modes of the paper's Fig. 5
  and beyond (``color``, ``saliency``, ``fused``, ``asvm``, ``full``) are
  configs from :func:`jaxsal.config.config_for`.

Boxes: ``init``/``track`` take and :class:`Info` returns OTB boxes
``(x, y, w, h)`` with 1-based pixel coordinates, as benchmark files hold them.
Inside, a box is ``(cx, cy, w, h)`` in 0-based continuous coordinates:
``cx = x - 1 + w / 2``.

Per frame (``step``), in the paper's §3 numbering:

(2) eq. 2 dynamics on ``(cx, cy, log w, log h)`` (:func:`jaxsal.particle.propagate`),
    centres clipped into the frame, sides to ``[4 px, 1.5 x frame]``;
(3), (5) every particle's box is scored by :func:`jaxsal.appearance.score_boxes`:
    colour histograms (eq. 5) on the bin map, saliency histograms ``H_s`` on the
    fused map (eq. 9), Bhattacharyya distances to the target models, eq. 10 with
    ``alpha_t = mean(rho_c) / (mean(rho_c) + mean(rho_s))`` (``mode="fused"``;
    0 for ``"color"``, 1 for ``"saliency"``), a background-ring factor
    ``exp(-lam_ring BC(ring, q_c))`` (not in the paper: a box that is too small
    has target colours around it; ``lam_ring = 0`` turns it off) and, with an
    ASVM (``svm_budget > 0``), ``gamma`` times its decision value; the scores
    are added to the log-weights and normalised with logsumexp;
(4) with ``redetect > 0`` and the last confidence below ``redetect_below``, boxes
    on the strongest saliency peaks (:mod:`jaxsal.redetect`) are scored the same
    way and replace the weakest particles when they score higher than those and
    beat the best particle by ``redetect_margin`` (verification);
    the estimate is the weighted mean of the particle states (position
    arithmetically, width and height geometrically, i.e. in log space);
    the target models are blended towards the estimate's histograms with rate
    ``update_rate`` only when the estimate matches well
    (``rho_c <= update_max_rho`` and not lost), so an occluder does not overwrite them;
(6) the ASVM learns from 2 positive and 10 negative boxes around the estimate
    when the confidence is at least ``learn_min_conf`` (Algorithm 2: add,
    warm-started SMO updates, r counters and the l-round decrement);
(7) systematic resampling when ``ESS < resample_ess * N`` keeps the
    high-weight particles.

``confidence`` is eq. 10's likelihood at the estimate,
``(1 - alpha) exp(-lam rho_c^2) + alpha exp(-lam_s rho_s^2)`` in ``[0, 1]``;
with an ASVM it is the geometric mean of that and ``sigmoid(2 f(x_est))``.
``lost`` is ``confidence < lost_below``. How they relate to IoU on the real
targets is in ``experiments/results/ablation.md``.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike

from jaxsal import appearance, particle, redetect, svm
from jaxsal.config import (
    MODES,
    SVM_NEGATIVES,
    SVM_POSITIVES,
    Features,
    Info,
    TrackerConfig,
    TrackerParams,
    TrackerState,
    cxcywh_to_xywh,
    xywh_to_cxcywh,
)
from jaxsal.color import hsi_bin_indices, rgb_to_hsi
from jaxsal.saliency import downsample, saliency_components, working_factor

__all__ = [
    "MODES",
    "TrackerConfig",
    "TrackerParams",
    "TrackerState",
    "Features",
    "Info",
    "frame_features",
    "init",
    "step",
    "track",
    "track_batch",
    "check_box",
    "xywh_to_cxcywh",
    "cxcywh_to_xywh",
]

# --------------------------------------------------------------------------- features


def _bin_map(config: TrackerConfig, frame: jax.Array) -> jax.Array:
    k = appearance.color_factor(config, frame.shape[0], frame.shape[1])
    rgb = downsample(frame, k) if k > 1 else frame
    return hsi_bin_indices(rgb_to_hsi(rgb), config.color_bins)


def _features_batch(config: TrackerConfig, pft_sigma, frames, prev_intensity) -> Features:
    """Traceable: features of ``(T, H, W, 3)`` frames, motion chained from ``prev_intensity``."""
    bins = jax.vmap(functools.partial(_bin_map, config))(frames)
    comps, inten = saliency_components(frames, prev_intensity, pft_sigma, config.long_side)
    return Features(bins, comps, inten)


def frame_features(config: TrackerConfig, params: TrackerParams, frame: ArrayLike, prev_intensity: ArrayLike | None = None) -> Features:
    """Features of one ``(H, W, 3)`` RGB frame (``prev_intensity=None``: no motion)."""
    frame = jnp.asarray(frame)
    _check_frames(frame[None])
    feats = _features_batch(config, jnp.asarray(params.pft_sigma, jnp.float32), frame[None], prev_intensity)
    return jax.tree_util.tree_map(lambda a: a[0], feats)


# --------------------------------------------------------------------------- core


def _normalised(h: jax.Array, fallback: jax.Array) -> jax.Array:
    tot = jnp.sum(h)
    return jnp.where(tot > 0, h / jnp.where(tot > 0, tot, 1.0), fallback)


def _svm_boxes(box: jax.Array, neg_distance: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The frame's ASVM training boxes around ``box``: ``(n, 4)`` and labels ``(n,)`` (±1)."""
    rel = jnp.asarray(SVM_POSITIVES + SVM_NEGATIVES, jnp.float32)
    npos = len(SVM_POSITIVES)
    shift = jnp.where(jnp.arange(rel.shape[0]) >= npos, neg_distance, 1.0)[:, None] * rel[:, :2]
    centres = box[None, :2] + shift * box[None, 2:]
    sizes = box[None, 2:] * rel[:, 2:3]
    labels = jnp.where(jnp.arange(rel.shape[0]) < npos, 1.0, -1.0)
    return jnp.concatenate([centres, sizes], axis=-1), labels


def _learn(config, params, maps, svm_state, box, learn, n_iter):
    """§3 (6): add this frame's samples around ``box`` (if ``learn``), retrain, Step 3 bookkeeping."""
    sp = appearance.svm_params(params)
    boxes, labels = _svm_boxes(box, params.neg_distance)
    hc, hs = appearance.histograms(config, maps, boxes)
    inside = jnp.sum(hc, axis=-1) > 0  # samples wholly outside the frame teach nothing
    mask = inside & learn
    new = svm.add_samples(svm_state, appearance.features(hc, hs, params.svm_saliency_weight), labels, sp, kernel="rbf", mask=mask)
    new = svm.fit_steps(new, sp, kernel="rbf", n_iter=n_iter)
    new = svm.prune(new, sp)
    # Nothing learned this frame: keep the buffer as it was (Step 3 counts rounds of training).
    return jax.tree_util.tree_map(lambda a, b: jnp.where(jnp.any(mask), a, b), new, svm_state)


def _init_core(key, config: TrackerConfig, params: TrackerParams, feats: Features, box_cxcywh, frame_hw) -> TrackerState:
    maps = appearance.frame_maps(config, params, feats, frame_hw)
    hc, hs = appearance.histograms(config, maps, box_cxcywh[None])
    x0 = jnp.broadcast_to(particle.states_from_boxes(box_cxcywh), (config.n_particles, 4))
    x = particle.propagate(
        key, x0, x0,
        sigma_pos=params.sigma_pos * params.init_spread,
        sigma_scale=params.sigma_scale * params.init_spread,
        sigma_aspect=params.sigma_aspect * params.init_spread,
        velocity=0.0,
    )
    x = particle.clip_states(x, *frame_hw)
    n = config.n_particles
    svm_state = None
    if config.svm_budget:
        svm_state = svm.init(config.svm_budget, config.feature_dim)
        svm_state = _learn(config, params, maps, svm_state, box_cxcywh, jnp.bool_(True), 4 * config.svm_iters)
    return TrackerState(
        particles=x,
        prev_particles=x,
        log_weights=jnp.full((n,), -jnp.log(jnp.float32(n))),
        color_model=hc[0],
        saliency_model=hs[0],
        box=box_cxcywh.astype(jnp.float32),
        prev_intensity=feats.intensity,
        confidence=jnp.float32(1.0),
        svm=svm_state,
        t=jnp.zeros((), jnp.int32),
    )


def _confidence(params: TrackerParams, est: appearance.Scores, alpha, with_svm: bool) -> jax.Array:
    """Confidence in [0, 1]: eq. 10's likelihood at the estimate, and with the ASVM the
    geometric mean of that and the ASVM's ``sigmoid(2 f(x_est))``."""
    like = jnp.exp(particle.likelihood(est.rho_color, est.rho_saliency, alpha, params.lam, params.lam_saliency))
    if not with_svm:
        return like
    return jnp.sqrt(like * jax.nn.sigmoid(2.0 * est.svm_score))


def _step_core(key, config: TrackerConfig, params: TrackerParams, state: TrackerState, feats: Features, frame_hw):
    k_dyn, k_res = jax.random.split(key)
    height, width = frame_hw
    maps = appearance.frame_maps(config, params, feats, frame_hw)

    # (2) eq. 2 dynamics
    x = particle.propagate(
        k_dyn, state.particles, state.prev_particles,
        sigma_pos=params.sigma_pos, sigma_scale=params.sigma_scale,
        sigma_aspect=params.sigma_aspect, velocity=params.velocity,
    )
    x = particle.clip_states(x, height, width)
    x_prev = state.particles

    # (3), (5) eq. 10 (+ ring, + ASVM) weights of the particles
    sc, alpha = appearance.score_boxes(config, params, maps, particle.boxes_from_states(x), state.color_model, state.saliency_model, state.svm)
    log_w = state.log_weights + sc.loglik
    injected = jnp.zeros((config.n_particles,), bool)

    # (4) salient regions replace the weakest particles
    if config.redetect:
        cand, valid = redetect.candidate_boxes(maps.saliency, config.redetect, maps.saliency_factor, state.box[2:])
        cs, _ = appearance.score_boxes(config, params, maps, cand, state.color_model, state.saliency_model, state.svm, alpha)
        prior = jax.nn.logsumexp(state.log_weights) - jnp.log(jnp.float32(config.n_particles))
        cand_ll = prior + cs.loglik
        verified = cand_ll > jnp.max(log_w) + params.redetect_margin  # beats the best particle by the margin
        cand_lw = jnp.where(valid & verified & (state.confidence < params.redetect_below), cand_ll, -jnp.inf)
        _, weakest = lax.top_k(-log_w, config.redetect)
        take = cand_lw > log_w[weakest]
        slots = jnp.where(take, weakest, config.n_particles)  # out of range: dropped
        cstates = particle.clip_states(particle.states_from_boxes(cand), height, width)
        x = x.at[slots].set(cstates, mode="drop")
        x_prev = x_prev.at[slots].set(cstates, mode="drop")  # a jump has no velocity
        log_w = log_w.at[slots].set(cand_lw, mode="drop")
        injected = injected.at[slots].set(True, mode="drop")

    log_w = particle.normalise(log_w)
    est = particle.estimate(x, log_w)
    redetected = jnp.sum(jnp.where(injected, jnp.exp(log_w), 0.0)) > 0.5

    # Models and confidence at the estimate.
    es, _ = appearance.score_boxes(config, params, maps, est[None], state.color_model, state.saliency_model, state.svm, alpha)
    es = jax.tree_util.tree_map(lambda a: a[0], es)
    confidence = _confidence(params, es, alpha, state.svm is not None)
    good = (es.rho_color <= params.update_max_rho) & (confidence >= params.lost_below)
    rate = jnp.where(good, jnp.clip(params.update_rate, 0.0, 1.0), 0.0)
    cmodel = _normalised((1.0 - rate) * state.color_model + rate * es.hist_color, state.color_model)
    smodel = _normalised((1.0 - rate) * state.saliency_model + rate * es.hist_saliency, state.saliency_model)

    # (6) the ASVM learns from this frame when it is confident
    svm_state, learned = state.svm, jnp.bool_(False)
    if state.svm is not None:
        learned = confidence >= params.learn_min_conf
        svm_state = _learn(config, params, maps, state.svm, est, learned, config.svm_iters)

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
        color_model=cmodel,
        saliency_model=smodel,
        box=est,
        prev_intensity=feats.intensity,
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
        updated=good,
        svm_score=es.svm_score,
        learned=learned,
        redetected=redetected,
    )
    if config.record_particles:  # the cloud whose weighted mean is ``est``: before resampling
        info = info._replace(particles=particle.boxes_from_states(x), particle_weights=jnp.exp(log_w))
    return new_state, info


# --------------------------------------------------------------------------- validation


def _check_frames(frames: jax.Array) -> None:
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must have shape (T, H, W, 3) (RGB), got {tuple(frames.shape)}")
    if frames.dtype != jnp.uint8 and not jnp.issubdtype(frames.dtype, jnp.floating):
        raise TypeError(f"frames must be uint8 or float in [0, 1], got {frames.dtype}")
    if frames.shape[0] < 1 or frames.shape[1] < 1 or frames.shape[2] < 1:
        raise ValueError(f"frames must be non-empty, got shape {tuple(frames.shape)}")


def check_box(box, height: int, width: int) -> np.ndarray:
    """Validate an OTB ``(x, y, w, h)`` start box for a ``height x width`` frame.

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
    if x - 1 >= width or y - 1 >= height or x - 1 + w <= 0 or y - 1 + h <= 0:
        raise ValueError(f"box {b.tolist()} lies outside the {width}x{height} frame")
    return b


def _check_params(params: TrackerParams) -> TrackerParams:
    if not isinstance(params, TrackerParams):
        raise TypeError(f"params must be a TrackerParams, got {type(params).__name__}")
    for name, v in zip(TrackerParams._fields, params):
        a = np.asarray(v)
        if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            raise TypeError(f"TrackerParams.{name} must be a real number, got {a.dtype}")
        if np.any(np.isnan(a)):
            raise ValueError(f"TrackerParams.{name} is NaN")
    return params.as_arrays()


# --------------------------------------------------------------------------- public API


@functools.partial(jax.jit, static_argnames=("config", "frame_hw"))
def _init_jit(key, config, params, frame, box, frame_hw, next_frame=None):
    prev = None
    if next_frame is not None:  # |I_1 - I_0| is frame 0's motion as much as frame 1's
        k = working_factor(frame_hw[0], frame_hw[1], config.long_side)
        prev = jnp.mean(downsample(next_frame, k), axis=-1)
    feats = jax.tree_util.tree_map(lambda a: a[0], _features_batch(config, params.pft_sigma, frame[None], prev))
    return _init_core(key, config, params, feats, box, frame_hw)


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
      config: static :class:`TrackerConfig`.
      params: :class:`TrackerParams` (scalars).
      frame: ``(H, W, 3)`` RGB frame, ``uint8`` or float in ``[0, 1]``.
      box: OTB ``(x, y, w, h)``, 1-based, with positive size and overlapping the frame.
      next_frame: the following frame, if known: eq. 6's motion of the first
        frame is then ``|I_1 - I_0|`` and the saliency model includes motion
        like every later frame's map (without it the first map has no motion
        term and the saliency model starts biased). :func:`track` passes it.

    Returns:
      :class:`TrackerState`.

    Example:
      >>> import jax
      >>> from jaxsal.synthetic import synthetic_clip
      >>> from jaxsal.tracker import TrackerConfig, TrackerParams, init, step
      >>> clip = synthetic_clip(n_frames=3, height=64, width=80)
      >>> cfg, prm = TrackerConfig(n_particles=32), TrackerParams()
      >>> state = init(jax.random.key(0), cfg, prm, clip.frames[0], clip.boxes[0], next_frame=clip.frames[1])
      >>> state, info = step(jax.random.key(1), cfg, prm, state, clip.frames[1])
      >>> info.box.shape
      (4,)
    """
    frame = jnp.asarray(frame)
    _check_frames(frame[None])
    height, width = frame.shape[:2]
    if next_frame is not None:
        next_frame = jnp.asarray(next_frame)
        if next_frame.shape != frame.shape:
            raise ValueError(f"next_frame shape {tuple(next_frame.shape)} differs from frame shape {tuple(frame.shape)}")
    b = check_box(box, height, width)
    return _init_jit(key, config, _check_params(params), frame, xywh_to_cxcywh(b), (height, width), next_frame)


@functools.partial(jax.jit, static_argnames=("config",))
def _step_frame_jit(key, config, params, state, frame):
    feats = jax.tree_util.tree_map(lambda a: a[0], _features_batch(config, params.pft_sigma, frame[None], state.prev_intensity))
    return _step_core(key, config, params, state, feats, frame.shape[:2])


@functools.partial(jax.jit, static_argnames=("config", "frame_hw"))
def _step_feats_jit(key, config, params, state, feats, frame_hw):
    return _step_core(key, config, params, state, feats, frame_hw)


def step(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    state: TrackerState,
    frame: ArrayLike | None,
    features: Features | None = None,
    *,
    frame_hw: tuple[int, int] | None = None,
) -> tuple[TrackerState, Info]:
    """Track one frame (§3 (2)-(7)); pure.

    Args:
      key: PRNG key.
      config, params, state: as from :func:`init`.
      frame: ``(H, W, 3)`` RGB frame; may be ``None`` when ``features`` are given
        (then ``frame_hw`` is required).
      features: precomputed :class:`Features` of this frame (from
        :func:`frame_features` with ``state.prev_intensity``), or ``None``.

    Returns:
      ``(state, info)``.
    """
    params = _check_params(params)
    if features is None:
        if frame is None:
            raise ValueError("step needs a frame or its features")
        frame = jnp.asarray(frame)
        _check_frames(frame[None])
        return _step_frame_jit(key, config, params, state, frame)
    if frame_hw is None:
        if frame is None:
            raise ValueError("step with features and no frame needs frame_hw=(H, W)")
        frame_hw = tuple(np.shape(frame)[:2])
    return _step_feats_jit(key, config, params, state, features, tuple(int(v) for v in frame_hw))


def _chunk_body(config: TrackerConfig, frame_hw, params, state, frames, keys, valid):
    feats = _features_batch(config, params.pft_sigma, frames, state.prev_intensity)

    def body(s, inp):
        k, f, ok = inp
        s2, info = _step_core(k, config, params, s, f, frame_hw)
        s2 = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), s2, s)
        return s2, info

    return lax.scan(body, state, (keys, feats, valid))


@functools.partial(jax.jit, static_argnames=("config", "frame_hw"))
def _chunk_jit(config, frame_hw, params, state, frames, keys, valid):
    return _chunk_body(config, frame_hw, params, state, frames, keys, valid)


@functools.partial(jax.jit, static_argnames=("config", "frame_hw"))
def _chunk_batch_jit(config, frame_hw, params, state, frames, keys, valid):
    fn = functools.partial(_chunk_body, config, frame_hw)
    return jax.vmap(fn, in_axes=(0, 0, None, None, None))(params, state, frames, keys, valid)


def _pad_chunk(frames: np.ndarray, keys, size: int):
    """A short last chunk padded to the static ``size`` (its last frame and key
    repeated), so nothing re-traces; ``valid`` is False on the padded steps,
    which leave the state alone."""
    n = frames.shape[0]
    valid = np.ones((size,), bool)
    if n < size:
        frames = np.concatenate([frames, np.repeat(frames[-1:], size - n, axis=0)])
        keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], size - n, axis=0)])
        valid[n:] = False
    return frames, keys, valid


def _frame_keys(key: jax.Array, n: int) -> jax.Array:
    """Key for frame ``t`` (``t = 0`` is init): independent of the chunking."""
    return jax.random.split(key, n)


def _run(key, config, params, frames, box, batched: bool, chunk_times: list | None = None):
    frames_np = frames if isinstance(frames, np.ndarray) else np.asarray(frames)
    _check_frames(jnp.asarray(frames_np[:1]))
    if frames_np.dtype != np.uint8 and not np.issubdtype(frames_np.dtype, np.floating):
        raise TypeError(f"frames must be uint8 or float in [0, 1], got {frames_np.dtype}")
    t_total, height, width = frames_np.shape[:3]
    b = check_box(box, height, width)
    box_c = xywh_to_cxcywh(b)
    keys = _frame_keys(key, t_total)
    frame_hw = (height, width)
    tick = time.perf_counter()
    first = jnp.asarray(frames_np[0])
    nxt = jnp.asarray(frames_np[1]) if t_total > 1 else None
    if batched:
        state = jax.vmap(lambda p: _init_jit(keys[0], config, p, first, box_c, frame_hw, nxt))(params)
    else:
        state = _init_jit(keys[0], config, params, first, box_c, frame_hw, nxt)
    state0 = state
    infos = []
    c = config.chunk
    for start in range(1, t_total, c):
        stop = min(start + c, t_total)
        n = stop - start
        chunk, ks, valid = _pad_chunk(frames_np[start:stop], keys[start:stop], c)
        fn = _chunk_batch_jit if batched else _chunk_jit
        state, info = fn(config, frame_hw, params, state, jnp.asarray(chunk), ks, jnp.asarray(valid))
        if chunk_times is not None:
            jax.block_until_ready(info)
            now = time.perf_counter()
            chunk_times.append((n + (start == 1), now - tick))  # the first chunk carries init
            tick = now
        axis = 1 if batched else 0
        infos.append(jax.tree_util.tree_map(lambda a: lax.slice_in_dim(a, 0, n, axis=axis), info))
    lead = (jax.tree_util.tree_leaves(params)[0].shape[0],) if batched else ()
    info0 = _first_info(box_c, lead, state0 if config.record_particles else None)
    return state, [info0, *infos]


def _first_info(box_c, lead=(), state0: TrackerState | None = None):
    """Frame 0's :class:`Info` (the given box); with ``state0``, the initial cloud as its particles."""
    one = lambda v, dt=jnp.float32: jnp.full(lead + (1,), v, dt)  # noqa: E731
    info = Info(
        box=jnp.broadcast_to(cxcywh_to_xywh(box_c), lead + (1, 4)),
        confidence=one(1.0), lost=one(False, bool), ess=one(jnp.nan), alpha=one(jnp.nan),
        rho_color=one(0.0), rho_saliency=one(0.0), updated=one(False, bool),
        svm_score=one(0.0), learned=one(False, bool), redetected=one(False, bool),
    )
    if state0 is not None:
        axis = len(lead)  # the frame axis, after a batch axis
        info = info._replace(
            particles=jnp.expand_dims(particle.boxes_from_states(state0.particles), axis),
            particle_weights=jnp.expand_dims(jnp.exp(state0.log_weights), axis),
        )
    return info


def track(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: ArrayLike,
    box: ArrayLike,
    *,
    chunk_times: list | None = None,
) -> tuple[TrackerState, Info]:
    """Track a target through ``T`` frames: ``init`` on frame 0, ``step`` on the rest.

    Frame-only features are computed ``config.chunk`` frames at a time with
    vmap; ``step`` runs under ``lax.scan``. Shapes are fixed per
    ``(config, frame size)``: a second call with the same shapes does not
    recompile, whatever ``T``. The same key gives the same boxes.

    Args:
      key: PRNG key.
      config: :class:`TrackerConfig`.
      params: :class:`TrackerParams` of scalars.
      frames: ``(T, H, W, 3)`` RGB frames (NumPy or JAX), ``uint8`` or float in ``[0, 1]``.
      box: OTB ``(x, y, w, h)`` of the target in frame 0.
      chunk_times: if a list, ``(frames, seconds)`` of each chunk is appended
        (waiting for each chunk's result; the first includes ``init``).

    Returns:
      ``(final_state, info)`` where every :class:`Info` field has a leading
      axis ``T``; ``info.box[0]`` is the given box. With
      ``config.record_particles``, ``info.particles`` is ``(T, N, 4)`` and
      ``info.particle_weights`` ``(T, N)`` (frame 0: the initial cloud);
      otherwise both are ``None``.

    Example:
      >>> import jax
      >>> from jaxsal.synthetic import synthetic_clip
      >>> from jaxsal.tracker import TrackerConfig, TrackerParams, track
      >>> clip = synthetic_clip(n_frames=8, height=64, width=80)
      >>> _, info = track(jax.random.key(0), TrackerConfig(n_particles=32, chunk=4), TrackerParams(), clip.frames, clip.boxes[0])
      >>> info.box.shape
      (8, 4)
    """
    params = _check_params(params)
    if any(np.ndim(v) != 0 for v in params):
        raise ValueError("track takes scalar TrackerParams; use track_batch for a batch")
    state, infos = _run(key, config, params, frames, box, batched=False, chunk_times=chunk_times)
    info = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, axis=0), *infos)
    return state, info


def track_batch(key: jax.Array, config: TrackerConfig, params: TrackerParams, frames: ArrayLike, box: ArrayLike) -> tuple[TrackerState, Info]:
    """:func:`track` for a batch of ``P`` parameter settings at once (vmapped, one compile).

    Every leaf of ``params`` must be a ``(P,)`` array (use
    ``jax.tree_util.tree_map`` to broadcast scalars). All settings share the
    key, so configuration ``p`` gets the boxes ``track`` would give it alone.

    Returns:
      ``(final_states, info)`` with a leading axis ``P`` (info: ``(P, T, ...)``).
    """
    params = _check_params(params)
    sizes = {np.shape(v) for v in params}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ValueError(f"track_batch needs every TrackerParams leaf of shape (P,), got shapes {sorted(sizes)}")
    state, infos = _run(key, config, params, frames, box, batched=True)
    info = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, axis=1), *infos)
    return state, info
