"""The tracker's float parameters: :class:`TrackerParams`, their valid ranges and checks.

Every float knob of the tracker is a leaf of :class:`TrackerParams`, so a
batch of settings (every leaf of shape ``(P,)``) vmaps through the kernel
without recompiling, and ``jax.grad`` can differentiate through it. The
traced kernel never checks values; the checked wrappers
(:func:`jaxsal.tracker.track` and friends) call :func:`check_params`, which
applies :func:`param_problems`'s rules to every element.

The defaults are those of the ``full`` preset; every preset of
:mod:`jaxsal.presets` carries its own parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "TrackerParams",
    "PARAM_RANGES",
    "PARAM_OPEN_LOW",
    "FEATURE_PARAMS",
    "param_problems",
    "check_params",
    "stack_params",
]


class TrackerParams(NamedTuple):
    """Every float knob of the tracker, a pytree of scalars (or ``(P,)`` arrays for a batch).

    The paper's own choices are ``lam_saliency = lam``, ``lam_ring = 0``,
    ``svm_weight = 0`` (eq. 10 alone) and 1/3 for each saliency weight (the
    ``paper`` preset).

    Attributes:
      lam: ``lambda`` of eq. 10 for the colour term.
      lam_saliency: ``lambda`` for the saliency term (the paper uses one
        ``lambda`` for both: ``lam_saliency = lam``).
      saliency_mix: factor on eq. 10's ``alpha_t`` for ``likelihood="fused"``
        (1: the paper's eq. 10; 0: colour only), so a search can weigh the cues.
      lam_ring: weight of the background-contrast factor
        ``exp(-lam_ring BC(ring, q))`` (0: the paper's eq. 10 alone).
      sigma_pos: position noise, a fraction of the box's width / height (eq. 2's ``v``).
      sigma_scale: log-scale noise (shared by width and height).
      sigma_aspect: independent log-width / log-height noise.
      velocity: second-order term of eq. 2's ``A`` (0: random walk, 1: constant velocity).
      init_spread: factor on the noise for the initial particle cloud.
      w_color, w_intensity, w_motion: eq. 9's ``w_c, w_I, w_M``.
      pft_sigma: PFT smoothing (working-size pixels); the only parameter the
        frame features depend on (:data:`FEATURE_PARAMS`).
      update_rate: target-model forgetting rate.
      update_max_rho: the models update only when ``rho_c`` at the estimate is at most this.
      resample_ess: resample when ESS < this fraction of N.
      lost_below: ``lost`` when confidence is below this.
      lam_contrast: weight of the discriminative colour contrast (``surround > 1``).
      background_rate: the background model's update rate (``surround > 1``).
      lam_gradient: ``lambda`` of the shape cue, ``exp(-lam_gradient rho_g^2)`` (``gradient_bins > 0``).
      lam_cf: weight of the correlation template's response (``cf_size > 0``).
      cf_rate: the template's learning rate.
      cf_reg: its ridge regularisation, relative to the mean spectral energy.
      cf_sigma: its Gaussian label's width, in window pixels.
      scale_rate: how far the estimate (and the particle cloud) moves towards
        the best scale of the explicit scale search (``scale_steps > 0``) or of
        the scale filter (``dsst_scales > 0``); 0: not at all.
      dsst_rate: the scale filter's learning rate (DSST: 0.025).
      dsst_sigma: its Gaussian label's width, in scale steps (DSST: ``sqrt(33) / 4``);
        its ridge regularisation is ``cf_reg``.
      svm_weight: weight of the ASVM decision value in the log-weights (0: eq. 10 alone).
      svm_C: the ASVM's box constraint.
      svm_gamma: the ASVM's RBF width (``K = exp(-gamma ||x - x'||^2)``, the
        paper's ``p`` of Table 2; ``gamma`` means this everywhere in jaxsal).
      svm_l: Algorithm 2's threshold ``l`` (paper: 4).
      svm_saliency_weight: ``beta``, the saliency histogram's weight in the
        ASVM feature (:func:`jaxsal.appearance.svm_features`).
      svm_gradient_weight: ``beta_g``, the gradient descriptor's weight in it.
      neg_distance: offset of the negative samples, in box sizes.
      learn_min_conf: the ASVM learns from a frame only when the confidence is at least this.
      redetect_below: re-detection runs when the last frame's confidence is
        below this (1: every frame, 0: never).
      redetect_margin: a re-detection candidate replaces a particle only when
        its log-likelihood beats the best particle's by this much (and the
        weakest particle's): a verification step, so an uncertain tracker does
        not jump to a look-alike. -100: no verification.
    """

    lam: ArrayLike = 17.5
    lam_saliency: ArrayLike = 40.0
    saliency_mix: ArrayLike = 1.0
    lam_ring: ArrayLike = 6.0
    sigma_pos: ArrayLike = 0.23
    sigma_scale: ArrayLike = 0.004
    sigma_aspect: ArrayLike = 0.005
    velocity: ArrayLike = 0.12
    init_spread: ArrayLike = 1.0
    w_color: ArrayLike = 1.0 / 3.0
    w_intensity: ArrayLike = 1.0 / 3.0
    w_motion: ArrayLike = 1.0 / 3.0
    pft_sigma: ArrayLike = 3.2
    update_rate: ArrayLike = 0.1
    update_max_rho: ArrayLike = 0.31
    resample_ess: ArrayLike = 0.22
    lost_below: ArrayLike = 0.1
    lam_contrast: ArrayLike = 10.0
    background_rate: ArrayLike = 0.2
    lam_gradient: ArrayLike = 10.0
    lam_cf: ArrayLike = 8.0
    cf_rate: ArrayLike = 0.02
    cf_reg: ArrayLike = 0.01
    cf_sigma: ArrayLike = 1.0
    scale_rate: ArrayLike = 0.5
    dsst_rate: ArrayLike = 0.025
    dsst_sigma: ArrayLike = 1.44
    svm_weight: ArrayLike = 2.4
    svm_C: ArrayLike = 1.4
    svm_gamma: ArrayLike = 1.0
    svm_l: ArrayLike = 4.0
    svm_saliency_weight: ArrayLike = 0.94
    svm_gradient_weight: ArrayLike = 1.0
    neg_distance: ArrayLike = 0.79
    learn_min_conf: ArrayLike = 0.48
    redetect_below: ArrayLike = 0.0
    redetect_margin: ArrayLike = 0.0

    def as_arrays(self) -> TrackerParams:
        """The same parameters as float32 JAX arrays (what the jitted core takes)."""
        return TrackerParams(*(jnp.asarray(v, jnp.float32) for v in self))


# The parameters the frame-only features (kernel.features) depend on: settings
# that agree on these share one feature pass in a sweep.
FEATURE_PARAMS: tuple[str, ...] = ("pft_sigma",)

# The valid interval ``[low, high]`` of every TrackerParams field (math.inf: unbounded).
# Closed at both ends, except that the fields in PARAM_OPEN_LOW must be strictly
# above their ``low`` (``pft_sigma`` in ``(0, inf)``, not ``[0, inf)``).
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "lam": (0.0, math.inf),
    "lam_saliency": (0.0, math.inf),
    "saliency_mix": (0.0, 1.0),
    "lam_ring": (0.0, math.inf),
    "sigma_pos": (0.0, math.inf),
    "sigma_scale": (0.0, math.inf),
    "sigma_aspect": (0.0, math.inf),
    "velocity": (0.0, 1.0),
    "init_spread": (0.0, math.inf),
    "w_color": (0.0, math.inf),
    "w_intensity": (0.0, math.inf),
    "w_motion": (0.0, math.inf),
    "pft_sigma": (0.0, math.inf),
    "update_rate": (0.0, 1.0),
    "update_max_rho": (0.0, 1.0),
    "resample_ess": (0.0, 1.0),
    "lost_below": (0.0, 1.0),
    "lam_contrast": (0.0, math.inf),
    "background_rate": (0.0, 1.0),
    "lam_gradient": (0.0, math.inf),
    "lam_cf": (0.0, math.inf),
    "cf_rate": (0.0, 1.0),
    "cf_reg": (0.0, math.inf),
    "cf_sigma": (0.0, math.inf),
    "scale_rate": (0.0, 1.0),
    "dsst_rate": (0.0, 1.0),
    "dsst_sigma": (0.0, math.inf),
    "svm_weight": (0.0, math.inf),
    "svm_C": (0.0, math.inf),
    "svm_gamma": (0.0, math.inf),
    "svm_l": (1.0, math.inf),
    "svm_saliency_weight": (0.0, math.inf),
    "svm_gradient_weight": (0.0, math.inf),
    "neg_distance": (0.0, math.inf),
    "learn_min_conf": (0.0, 1.0),
    "redetect_below": (0.0, 1.0),
    "redetect_margin": (-100.0, 100.0),
}

# Fields whose lower bound in PARAM_RANGES is exclusive (they must be > low).
PARAM_OPEN_LOW: frozenset[str] = frozenset({"pft_sigma", "svm_C", "svm_gamma", "neg_distance", "cf_reg", "cf_sigma"})

_SALIENCY_WEIGHTS = ("w_color", "w_intensity", "w_motion")


def _fmt(x: float) -> str:
    return format(x, ".10g")


def _value_problem(name: str, v: Any) -> tuple[str | None, float | None]:
    """The problem of one scalar value of field ``name`` (or ``None``) and its float value."""
    if isinstance(v, (bool, np.bool_)):
        return f"{name} = {v!r} is a bool, not a number", None
    try:
        a = np.asarray(v)
    except Exception:  # anything that is not array-like
        return f"{name} = {v!r} is not a number", None
    if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        return f"{name} = {v!r} is not a real number", None
    if a.ndim != 0:
        return f"{name} is not a scalar (shape {a.shape})", None
    x = float(a)
    if math.isnan(x):
        return f"{name} is NaN", None
    if math.isinf(x):
        return f"{name} is {'inf' if x > 0 else '-inf'}", None
    with np.errstate(over="ignore", under="ignore"):
        x32 = float(np.float32(x))  # the tracker runs in float32
    if math.isinf(x32):
        return f"{name} = {x:g} overflows float32 (the tracker's precision)", None
    low, high = PARAM_RANGES[name]
    if name in PARAM_OPEN_LOW and x32 <= low:  # e.g. 1e-46 is 0 in float32
        return f"{name} = {_fmt(x)} must be above {_fmt(low)}" + (" in float32" if x > low else ""), None
    if x < low:
        return f"{name} = {_fmt(x)} is below its minimum {_fmt(low)}", None
    if x > high:
        return f"{name} = {_fmt(x)} is above its maximum {_fmt(high)}", None
    return None, x


def param_problems(params: TrackerParams | Mapping[str, Any]) -> list[str]:
    """The problems of scalar parameters, one human-readable line each; ``[]`` when valid.

    ``params`` is a :class:`TrackerParams` of scalars or a mapping ``name -> value``
    (fields it leaves out take the :class:`TrackerParams` defaults; an unknown name
    is a problem). Checked, in field order: the value is a real number (not a bool,
    a string or complex), a scalar, not NaN, finite, and inside
    :data:`PARAM_RANGES` (strictly above the low bound for :data:`PARAM_OPEN_LOW`);
    then that ``w_color, w_intensity, w_motion`` are not all 0. Pure NumPy.

    >>> param_problems(TrackerParams())
    []
    >>> param_problems({"sigma_pos": -0.1, "lam": float("nan")})
    ['lam is NaN', 'sigma_pos = -0.1 is below its minimum 0']
    """
    if isinstance(params, TrackerParams):
        values = dict(zip(TrackerParams._fields, params))
        problems = []
    elif isinstance(params, Mapping):
        problems = [f"unknown parameter {k!r}" for k in params if k not in PARAM_RANGES]
        values = {**TrackerParams()._asdict(), **{k: v for k, v in params.items() if k in PARAM_RANGES}}
    else:
        return [f"params must be a TrackerParams or a mapping, got {type(params).__name__}"]
    numbers: dict[str, float] = {}
    for name in TrackerParams._fields:
        problem, x = _value_problem(name, values[name])
        if problem is not None:
            problems.append(problem)
        else:
            numbers[name] = x
    if all(numbers.get(w) == 0.0 for w in _SALIENCY_WEIGHTS):
        problems.append(", ".join(_SALIENCY_WEIGHTS) + " are all 0")
    return problems


def check_params(params: TrackerParams, *, batched: bool = False) -> TrackerParams:
    """Validate concrete parameters and return them as float32 arrays (the wrappers' check).

    Args:
      params: a :class:`TrackerParams` of scalars, or with ``batched`` of
        ``(P,)`` arrays (scalars are broadcast to ``(P,)``).
      batched: whether a leading configuration axis is expected.

    Returns:
      The parameters as float32 JAX arrays.

    Raises:
      TypeError: not a :class:`TrackerParams`, or a leaf that is not real numbers.
      ValueError: a leaf of the wrong shape, or a value :func:`param_problems`
        rejects (named, with the configuration index for a batch).
    """
    if not isinstance(params, TrackerParams):
        raise TypeError(f"params must be a TrackerParams, got {type(params).__name__}")
    arrays = []
    for name, v in zip(TrackerParams._fields, params):
        a = np.asarray(v)
        if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            raise TypeError(f"TrackerParams.{name} must be a real number, got {a.dtype}")
        arrays.append(a)
    if batched:
        shapes = {a.shape for a in arrays if a.ndim}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(f"a batch needs every TrackerParams leaf of shape (P,), got shapes {sorted({a.shape for a in arrays})}")
        (n,) = next(iter(shapes))
        arrays = [np.broadcast_to(a, (n,)) for a in arrays]
    elif any(a.ndim for a in arrays):
        raise ValueError("expected scalar TrackerParams (use the batch functions for a batch)")
    rows = zip(*(a.reshape(-1) for a in arrays)) if batched else [tuple(a[()] for a in arrays)]
    for p, row in enumerate(rows):
        problems = param_problems(TrackerParams(*row))
        if problems:
            where = f"TrackerParams (configuration {p})" if batched else "TrackerParams"
            raise ValueError(f"{where}: {problems[0]}")
    return TrackerParams(*(jnp.asarray(a, jnp.float32) for a in arrays))


def stack_params(rows, base: TrackerParams | None = None) -> TrackerParams:
    """A batch :class:`TrackerParams` (leaves ``(P,)`` float32 NumPy) from ``P`` settings,
    each a :class:`TrackerParams` or a mapping of overrides of ``base`` (default:
    the :class:`TrackerParams` defaults; a preset's parameters for a sweep of it).

    >>> stack_params([{"lam": 10.0}, {"lam": 20.0}]).lam.tolist()
    [10.0, 20.0]
    """
    rows = list(rows)
    if not rows:
        raise ValueError("stack_params needs at least one setting")
    base = TrackerParams() if base is None else base
    full = [r if isinstance(r, TrackerParams) else base._replace(**dict(r)) for r in rows]
    return TrackerParams(*(np.asarray([float(r[i]) for r in full], np.float32) for i in range(len(TrackerParams._fields))))
