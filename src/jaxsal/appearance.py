"""How well a box matches the target: the cues, their models, eq. 10 and the ASVM score.

The tracker scores three kinds of boxes per frame the same way: the
propagated particles, the re-detection candidates at saliency peaks (§3 (4))
and the estimate. Everything here works on a batch of boxes ``(K, 4)``
``(cx, cy, w, h)`` in frame pixels and is traceable (called inside the
tracker's jit).

The cues of a box (:class:`BoxFeatures`), each compared with a target model
(:class:`Models`):

* the paper's colour histogram ``H_c`` (eq. 5) and saliency histogram ``H_s``
  (§4.2), fused by eq. 10 with Bhattacharyya distances ``rho_c, rho_s``;
* beyond the paper, each switched on by :class:`~jaxsal.config.TrackerConfig`:

  - a spatial layout (``color_cells > 1``): one colour histogram per cell of
    a ``c x c`` grid over the box; ``rho_c`` is then ``sqrt(1 - mean_cell BC)``
    against the per-cell model, so a box half on the target and half on a
    background of the same colours no longer matches;
  - the background ring (``ring > 1``): ``exp(-lam_ring BC(ring, q_c))``
    penalises boxes with target colours just outside them (too small);
  - a discriminative, background-normalised colour model (``surround > 1``,
    as distractor-aware trackers do): from the target model ``q`` and a
    histogram ``b`` of the target's surroundings, each colour's probability of
    being target ``P_u = q_u / (q_u + b_u)``; a box scores the contrast
    ``sum_u P_u (h_u - r_u)`` between its own histogram ``h`` and its ring's ``r``
    (high inside, low around: right position *and* size), weighted ``lam_contrast``;
  - a shape cue (``gradient_bins > 0``): a HOG-like descriptor of the box
    (:func:`jaxsal.histogram.box_gradient_histogram`) against a template,
    ``exp(-lam_gradient rho_g^2)``;
  - a correlation template (``cf_size > 0``, :mod:`jaxsal.correlation`): the
    response of a filter learned on the target's gradient channels, read at
    the box's centre, ``exp(lam_cf r)``: the cue that localises;

* the ASVM's decision value ``f(x)`` times ``svm_weight``.

A box's ASVM feature (§3 (3), the "support vector" of the paper's tracker) is
``x = [sqrt(H_c); sqrt(beta H_s); sqrt(beta_g G)]``: with the RBF kernel
``exp(-gamma ||x - x'||^2)`` and ``||x - x'||^2 = 2 (1 - BC_c) + 2 beta (1 - BC_s)
+ 2 beta_g (1 - BC_g)`` the kernel is a function of the Bhattacharyya
coefficients, the similarity eq. 10 already uses.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxsal import correlation, particle, scale_filter, svm
from jaxsal.config import TrackerConfig
from jaxsal.histogram import (
    SMOOTH_SQRT_GRAD_FLOOR,
    SQRT_GRAD_FLOOR,
    bhattacharyya,
    bhattacharyya_distance,
    box_cell_sums,
    box_gradient_histogram,
    box_histogram,
    capped_sqrt,
    saliency_bin_indices,
)
from jaxsal.params import TrackerParams
from jaxsal.saliency import fuse, working_factor
from jaxsal.state import Features, Models

__all__ = [
    "Maps",
    "BoxFeatures",
    "Scores",
    "color_factor",
    "frame_maps",
    "map_geometry",
    "box_features",
    "initial_models",
    "initial_template",
    "update_models",
    "svm_params",
    "svm_features",
    "grad_floor",
    "score_boxes",
    "alpha_for",
    "contrast",
    "correlation_response",
    "scale_search",
    "dsst_scale",
    "CONTRAST_FLOOR",
]

# Added to q + b in P_u = q_u / (q_u + b_u): a colour neither histogram has seen is 1/2-ish neutral.
CONTRAST_FLOOR = 1e-3


class Maps(NamedTuple):
    """One frame's maps: colour bins ``(Hc, Wc)``, saliency bins and the fused map ``(h, w)``,
    gradient orientation bins and magnitudes ``(Hc, Wc)`` (``None`` without the shape cue),
    the intensity ``(Hc, Wc)`` for the correlation template (``None`` without it), each in the
    top-left corner of its canvas (:class:`jaxsal.state.Features`); the saliency map's downsampling
    factor (``int32``), the reciprocals of both maps' factors (``float32``: a frame pixel ``x`` sits at
    ``x * scale`` in the map) and the maps' valid sizes ``(2,)`` ``int32``. All may be traced."""

    color_bins: jax.Array
    saliency_bins: jax.Array
    saliency: jax.Array
    orientation: jax.Array | None
    magnitude: jax.Array | None
    gray: jax.Array | None
    saliency_factor: jax.Array
    color_scale: jax.Array
    saliency_scale: jax.Array
    color_hw: jax.Array
    saliency_hw: jax.Array


class BoxFeatures(NamedTuple):
    """What boxes look like, ``K`` boxes.

    Attributes:
      color: ``(K, m)`` kernel-weighted colour histograms (eq. 5).
      cells: ``(K, c^2, m)`` per-cell colour histograms, or ``None`` (``color_cells == 1``).
      saliency: ``(K, m_s)`` saliency histograms ``H_s``.
      ring: ``(K, m)`` colour histograms of the ring around each box, or ``None`` (``ring == 0``).
      gradient: ``(K, D)`` gradient descriptors, or ``None`` (``gradient_bins == 0``).
    """

    color: jax.Array
    cells: jax.Array | None
    saliency: jax.Array
    ring: jax.Array | None
    gradient: jax.Array | None


class Scores(NamedTuple):
    """Per-box results of :func:`score_boxes`, each ``(K,)``, and the boxes' :class:`BoxFeatures`."""

    loglik: jax.Array
    rho_color: jax.Array
    rho_saliency: jax.Array
    rho_gradient: jax.Array
    contrast: jax.Array
    cf_response: jax.Array
    svm_score: jax.Array
    features: BoxFeatures


def color_factor(config: TrackerConfig, height: int, width: int) -> int:
    """Downsampling factor of the colour bin map (1: full resolution)."""
    if config.color_long_side <= 0:
        return 1
    return working_factor(height, width, config.color_long_side)


def _ceil_div(a, b):
    return -(-a // b)


def map_geometry(config: TrackerConfig, frame_hw) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """``(color_hw, color_factor, saliency_hw, saliency_factor)`` of ``(H, W)`` frames (``int32``,
    traceable): :func:`color_factor` and :func:`jaxsal.saliency.working_factor` / ``working_shape``
    in integer arithmetic, so that the frame size may be data rather than shape."""
    hw = jnp.asarray(frame_hw, jnp.int32)
    long = jnp.max(hw)
    ks = jnp.maximum(1, _ceil_div(long, config.long_side))
    kc = jnp.int32(1) if config.color_long_side <= 0 else jnp.maximum(1, _ceil_div(long, config.color_long_side))
    return _ceil_div(hw, kc), kc, _ceil_div(hw, ks), ks


def frame_maps(config: TrackerConfig, params: TrackerParams, feats: Features, frame_hw) -> Maps:
    """Fuse the saliency components with the params' weights (eq. 9) and bin them, once per frame.

    ``frame_hw``: the frame's ``(H, W)``, static or traced (the kernel passes ``feats.frame_hw``)."""
    fused = fuse(feats.saliency, jnp.stack([params.w_color, params.w_intensity, params.w_motion]))
    color_hw, kc, saliency_hw, ks = map_geometry(config, frame_hw)
    # The reciprocals, written out: XLA turns a division by a constant into a multiply by its reciprocal
    # (so this is what ``box / k`` computed when ``k`` was static), never a division by a traced value.
    one = jnp.float32(1.0)
    return Maps(
        feats.bins,
        saliency_bin_indices(fused, config.saliency_bins),
        fused,
        feats.orientation,
        feats.magnitude,
        feats.gray,
        ks,
        one / kc.astype(jnp.float32),
        one / ks.astype(jnp.float32),
        color_hw,
        saliency_hw,
    )


def _normalise_rows(sums: jax.Array) -> jax.Array:
    tot = jnp.sum(sums, axis=-1, keepdims=True)
    return jnp.where(tot > 0, sums / jnp.where(tot > 0, tot, 1.0), 0.0)


def _one_box(config: TrackerConfig, maps: Maps, box: jax.Array) -> BoxFeatures:
    cb = box * maps.color_scale
    d = config.histogram_gradient
    chw = maps.color_hw
    sums = box_cell_sums(maps.color_bins, cb, n_bins=config.n_color, grid=config.grid, cells=config.color_cells, gradient=d,
                         valid_hw=chw)
    color = _normalise_rows(jnp.sum(sums, axis=0))
    cells = _normalise_rows(sums) if config.color_cells > 1 else None
    sal = box_histogram(maps.saliency_bins, box * maps.saliency_scale, n_bins=config.saliency_bins,
                        grid=config.saliency_grid, gradient=d, valid_hw=maps.saliency_hw)
    ring = (box_histogram(maps.color_bins, cb, n_bins=config.n_color, grid=config.grid, ring=config.ring, gradient=d,
                          valid_hw=chw)
            if config.ring else None)
    grad = None
    if config.gradient_bins:
        grad = box_gradient_histogram(maps.orientation, maps.magnitude, cb, n_orientations=config.gradient_bins,
                                      grid=config.gradient_grid, cells=config.gradient_cells, gradient=d, valid_hw=chw)
    return BoxFeatures(color, cells, sal, ring, grad)


def box_features(config: TrackerConfig, maps: Maps, boxes: jax.Array) -> BoxFeatures:
    """The :class:`BoxFeatures` of ``(K, 4)`` boxes in frame pixels."""
    return jax.vmap(lambda b: _one_box(config, maps, b))(boxes)


def _surroundings(config: TrackerConfig, maps: Maps, box: jax.Array) -> jax.Array:
    """Colour histogram of the region between ``box`` and ``surround x box`` (the background model's sample)."""
    return box_histogram(maps.color_bins, box * maps.color_scale, n_bins=config.n_color, grid=config.grid, ring=config.surround,
                         gradient=config.histogram_gradient, valid_hw=maps.color_hw)


def initial_models(config: TrackerConfig, maps: Maps, box: jax.Array) -> Models:
    """Target (and background) models from one ``(4,)`` box (§3 (1))."""
    f = jax.tree_util.tree_map(lambda a: a[0], box_features(config, maps, box[None]))
    background = _surroundings(config, maps, box) if config.surround else None
    return Models(f.color, f.saliency, f.cells, background, f.gradient, None)


def _learn_template(config: TrackerConfig, params: TrackerParams, maps: Maps, template, box, learn):
    return correlation.learn(template, maps.gray, box * maps.color_scale, rate=params.cf_rate, padding=config.cf_padding,
                             sigma=params.cf_sigma, n_orientations=config.cf_orientations, learn=learn,
                             valid_hw=maps.color_hw)


def _learn_scales(config: TrackerConfig, params: TrackerParams, maps: Maps, model, box, learn):
    return scale_filter.learn(model, maps.gray, box * maps.color_scale, step=config.dsst_step, rate=params.dsst_rate,
                              sigma=params.dsst_sigma, n_orientations=config.cf_orientations, learn=learn,
                              valid_hw=maps.color_hw)


def initial_template(config: TrackerConfig, params: TrackerParams, maps: Maps, models: Models, box: jax.Array) -> Models:
    """``models`` with the correlation template and the scale filter learned on ``box`` (those the config has)."""
    if config.cf_size:
        t = _learn_template(config, params, maps, correlation.empty(config.cf_size, config.cf_orientations), box, True)
        models = models._replace(template=t)
    if config.dsst_scales:
        empty = scale_filter.empty(config.dsst_scales, config.dsst_size, config.cf_orientations)
        models = models._replace(scales=_learn_scales(config, params, maps, empty, box, True))
    return models


def dsst_scale(config: TrackerConfig, params: TrackerParams, maps: Maps, models: Models, box: jax.Array) -> jax.Array:
    """The scale filter's best size factor for ``box`` (``()``; 1 without a filter)."""
    if models.scales is None:
        return jnp.float32(1.0)
    return scale_filter.best_scale(models.scales, maps.gray, box * maps.color_scale, step=config.dsst_step,
                                   reg=params.cf_reg, n_orientations=config.cf_orientations, valid_hw=maps.color_hw)


def _blend(old, new, rate):
    if old is None:
        return None
    mixed = (1.0 - rate) * old + rate * new
    tot = jnp.sum(mixed, axis=-1, keepdims=True)
    ok = (tot > 0) & (rate > 0)  # rate 0 leaves the model exactly as it was
    return jnp.where(ok, mixed / jnp.where(tot > 0, tot, 1.0), old)


def update_models(config: TrackerConfig, params: TrackerParams, maps: Maps, models: Models, est: BoxFeatures,
                  box: jax.Array, good: jax.Array, tracking: jax.Array) -> Models:
    """Blend the models towards the estimate's features.

    Target models move with ``update_rate`` only when the estimate matches well
    (``good``), so an occluder does not overwrite them; the background model
    moves with ``background_rate`` on every frame that is not lost (``tracking``):
    the surroundings change faster than the target.

    Args:
      est: the estimate's :class:`BoxFeatures` (one box, no leading axis).
      box: the estimate ``(4,)``.
    """
    rate = jnp.where(good, jnp.clip(params.update_rate, 0.0, 1.0), 0.0)
    background = models.background
    if background is not None:
        brate = jnp.where(tracking, jnp.clip(params.background_rate, 0.0, 1.0), 0.0)
        background = _blend(background, _surroundings(config, maps, box), brate)
    template = models.template
    if template is not None:
        template = _learn_template(config, params, maps, template, box, good)
    scales = models.scales
    if scales is not None:
        scales = _learn_scales(config, params, maps, scales, box, good)
    return Models(
        color=_blend(models.color, est.color, rate),
        saliency=_blend(models.saliency, est.saliency, rate),
        cells=_blend(models.cells, est.cells, rate),
        background=background,
        gradient=_blend(models.gradient, est.gradient, rate),
        template=template,
        scales=scales,
    )


def correlation_response(config: TrackerConfig, params: TrackerParams, maps: Maps, models: Models, box: jax.Array):
    """The template's response ``(S, S)`` over the window around ``box`` (the last estimate), with
    that window's box in colour-map pixels; ``None`` without a template. Once per frame."""
    if models.template is None:
        return None
    cb = box * maps.color_scale
    r = correlation.response(models.template, maps.gray, cb, padding=config.cf_padding, reg=params.cf_reg,
                             n_orientations=config.cf_orientations, valid_hw=maps.color_hw)
    return r, cb


def svm_params(params: TrackerParams) -> svm.SVMParams:
    """The ASVM hyperparameters inside :class:`TrackerParams`."""
    return svm.SVMParams(C=params.svm_C, gamma=params.svm_gamma, l=params.svm_l, tol=jnp.float32(1e-3))


def grad_floor(config: TrackerConfig) -> float:
    """:func:`~jaxsal.histogram.capped_sqrt`'s floor for this config's histogram derivatives:
    ``SMOOTH_SQRT_GRAD_FLOOR`` with ``histogram_gradient="bilinear"``, else ``SQRT_GRAD_FLOOR``
    (values are the same either way)."""
    return SMOOTH_SQRT_GRAD_FLOOR if config.histogram_gradient == "bilinear" else SQRT_GRAD_FLOOR


def svm_features(feats: BoxFeatures, params: TrackerParams, floor: float = SQRT_GRAD_FLOOR) -> jax.Array:
    """ASVM features ``[sqrt(H_c); sqrt(beta H_s); sqrt(beta_g G)]``, ``(K, feature_dim)``.

    ``beta`` is ``svm_saliency_weight`` and ``beta_g`` ``svm_gradient_weight``
    (the gradient part only with the shape cue); ``floor``: the ``sqrt``'s
    derivative floor (:func:`grad_floor`).
    """
    beta = jnp.maximum(jnp.asarray(params.svm_saliency_weight, jnp.float32), 0.0)
    parts = [capped_sqrt(jnp.maximum(feats.color, 0.0), floor), capped_sqrt(beta * jnp.maximum(feats.saliency, 0.0), floor)]
    if feats.gradient is not None:
        beta_g = jnp.maximum(jnp.asarray(params.svm_gradient_weight, jnp.float32), 0.0)
        parts.append(capped_sqrt(beta_g * jnp.maximum(feats.gradient, 0.0), floor))
    return jnp.concatenate(parts, axis=-1)


def alpha_for(config: TrackerConfig, params: TrackerParams, rho_c: jax.Array, rho_s: jax.Array) -> jax.Array:
    """Eq. 10's ``alpha_t`` from the particle set (0 for ``likelihood="color"``, 1 for ``"saliency"``),
    times ``saliency_mix`` for ``"fused"`` (1: the paper's eq. 10; 0: colour only)."""
    if config.likelihood == "color":
        return jnp.float32(0.0)
    if config.likelihood == "saliency":
        return jnp.float32(1.0)
    return jnp.clip(params.saliency_mix, 0.0, 1.0) * particle.fusion_alpha(rho_c, rho_s)


def _color_distance(feats: BoxFeatures, models: Models, floor: float) -> jax.Array:
    if feats.cells is None:
        return bhattacharyya_distance(feats.color, models.color[None], grad_floor=floor)
    bc = jnp.mean(bhattacharyya(feats.cells, models.cells[None], grad_floor=floor), axis=-1)  # mean over cells
    return capped_sqrt(jnp.maximum(1.0 - bc, 0.0), floor)


def contrast(feats: BoxFeatures, models: Models) -> jax.Array:
    """The discriminative colour score ``sum_u P_u (h_u - r_u)`` of each box, in ``[-1, 1]``
    (``sum_u P_u h_u`` without a ring), with ``P_u = q_u / (q_u + b_u + floor)``."""
    p = models.color / (models.color + models.background + CONTRAST_FLOOR)
    inside = feats.color @ p
    return inside if feats.ring is None else inside - feats.ring @ p


def scale_search(config: TrackerConfig, params: TrackerParams, maps: Maps, box: jax.Array, models: Models,
                 svm_state: svm.SVMState | None, alpha: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Explicit scale search around the estimate: ``(best scale factor, its log-likelihood gain)``.

    The box at the scales ``scale_step^k``, ``k = -(n - 1)/2 .. (n - 1)/2``
    (``n = scale_steps``), keeps its centre and is scored by every cue; the
    correlation template is evaluated at each scale on a window of that scale
    (the template was learned on a window ``padding`` times the target, so it
    answers best where the window fits the target's true size). Ties go to 1.
    """
    n = config.scale_steps
    k = jnp.arange(n, dtype=jnp.float32) - (n - 1) / 2
    scales = jnp.float32(config.scale_step) ** k
    boxes = jnp.concatenate([jnp.broadcast_to(box[:2], (n, 2)), box[None, 2:] * scales[:, None]], axis=-1)
    sc, _ = score_boxes(config, params, maps, boxes, models, svm_state, alpha)
    ll = sc.loglik
    if models.template is not None:
        def at(b):
            cb = b * maps.color_scale
            r = correlation.response(models.template, maps.gray, cb, padding=config.cf_padding, reg=params.cf_reg,
                                     n_orientations=config.cf_orientations, valid_hw=maps.color_hw)
            return correlation.read_response(r, cb, cb[None, :2], config.cf_padding)[0]

        ll = ll + params.lam_cf * jax.vmap(at)(boxes)
    ll = ll - 1e-6 * jnp.abs(k)  # ties: the smaller change
    best = jnp.argmax(ll)
    return scales[best], ll[best] - ll[(n - 1) // 2]


def score_boxes(
    config: TrackerConfig,
    params: TrackerParams,
    maps: Maps,
    boxes: jax.Array,
    models: Models,
    svm_state: svm.SVMState | None,
    alpha: jax.Array | None = None,
    cf: tuple[jax.Array, jax.Array] | None = None,
    alpha_from: int | None = None,
) -> tuple[Scores, jax.Array]:
    """Log-likelihood of each box under every cue the config switches on.

    ``log w = log[(1 - a) e^{-lam rho_c^2} + a e^{-lam_s rho_s^2}] - lam_ring BC_ring
    + lam_contrast contrast - lam_gradient rho_g^2 + lam_cf r + svm_weight f(x)``.

    Args:
      alpha: eq. 10's ``alpha_t``; ``None`` computes it from these boxes (the
        particle set). Other boxes (candidates, the estimate) reuse the particles'.
      cf: this frame's :func:`correlation_response` (``None``: no template term).
      alpha_from: with ``alpha=None``, compute it from the first ``alpha_from``
        boxes only (static; ``None``: all), so that the particles and other
        boxes (the re-detection candidates) are scored in one batch, one pass
        of each histogram, with the particles' ``alpha_t``.

    Returns:
      ``(scores, alpha)``.
    """
    feats = box_features(config, maps, boxes)
    floor = grad_floor(config)
    rho_c = _color_distance(feats, models, floor)
    rho_s = bhattacharyya_distance(feats.saliency, models.saliency[None], grad_floor=floor)
    if alpha is None:
        alpha = alpha_for(config, params, rho_c[:alpha_from], rho_s[:alpha_from])
    loglik = particle.likelihood(rho_c, rho_s, alpha, params.lam, params.lam if config.single_lambda else params.lam_saliency)
    zeros = jnp.zeros_like(loglik)
    if feats.ring is not None:
        loglik = loglik - params.lam_ring * bhattacharyya(feats.ring, models.color[None], grad_floor=floor)
    c = zeros
    if models.background is not None:
        c = contrast(feats, models)
        loglik = loglik + params.lam_contrast * c
    rho_g = zeros
    if feats.gradient is not None:
        rho_g = bhattacharyya_distance(feats.gradient, models.gradient[None], grad_floor=floor)
        loglik = loglik - params.lam_gradient * rho_g**2
    r = zeros
    if cf is not None:
        resp, window = cf
        r = correlation.read_response(resp, window, boxes[:, :2] * maps.color_scale, config.cf_padding)
        loglik = loglik + params.lam_cf * r
    f = zeros
    if svm_state is not None:
        f = svm.decision_function(svm_state, svm_params(params), svm_features(feats, params, floor), kernel="rbf")
        # An empty or one-class buffer gives f = -rho (or 0): still finite.
        f = jnp.where(jnp.isfinite(f), f, 0.0)
        loglik = loglik + params.svm_weight * f
    return Scores(loglik, rho_c, rho_s, rho_g, c, r, f, feats), alpha
