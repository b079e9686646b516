"""The smooth tracking loss and the tracker's differentiable forward pass (``jax.grad`` through ``lax.scan``).

**The loss.** Per frame ``t >= 1`` with valid ground truth (all four values
``> 0``, the OTB rule), the Distance-IoU loss of the estimate ``b`` against the
ground truth ``g`` (Zheng et al., AAAI 2020)::

    l_t = 1 - IoU(b, g) + distance_weight * |c_b - c_g|^2 / diag(enclosing box of b and g)^2

averaged over the frames of a sequence; the search averages sequences with
equal weight (as OTB averages their curves). Why this one: the OTB success
AUC is the mean over 21 thresholds of the fraction of frames with
``IoU > thr``, i.e. (up to the 0.05 grid) the mean IoU, so ``1 - IoU`` is its
smooth counterpart. But ``IoU`` is flat (gradient 0) on every frame where the
estimate has lost the target, exactly the frames that matter; the second term
(in ``[0, 1)``, scale-free, like the size-normalised centre error) still pulls
the estimate towards the target there. A plain centre distance alone would
ignore scale, which the AUC does not.

**The forward pass** (:func:`build`) is the kernel's own ``init`` and ``step``
(:func:`jaxsal.kernel.build`) in a ``lax.scan`` whose body is wrapped in
:func:`jax.checkpoint`: the backward pass keeps only each step's carry
(particles, models, the last intensity map: ``O(T x (N + h w))`` floats) and
recomputes a step's internals when it needs them, so memory does not hold
``T`` steps' histograms. Frame ``t``'s key is ``fold_in(key, t)`` and frame
0's motion is taken against frame 1, as :func:`jaxsal.tracker.track` does, so
the boxes are ``track``'s boxes (up to float round-off).

**What the gradient sees, and what is held fixed.** The estimate is the
weighted mean of the particle states, so ``d estimate / d theta`` flows through
the log-weights (``lam``, ``lam_ring``, ``lam_contrast``, ``svm_weight``, ...) and,
for the noise scales and ``velocity``, through the particle positions
(eq. 2's ``v = sigma * noise``: the key fixes the noise). Discrete choices
carry no gradient, by construction of the kernel, and so are held at the
values the forward pass took:

* systematic resampling: the ancestor indices are integers (``searchsorted``),
  ``x[idx]`` passes the gradient of ``x`` along the fixed ancestry, and the
  reset to uniform weights cuts the weights' history (the choice of ancestors
  is not differentiated);
* the ESS test, the model-update gate, ``lost``, the ASVM's learning gate,
  re-detection's ``top_k`` slots and its verification: comparisons, no gradient;
* box histograms read pixels at ``floor`` of the box coordinates: piecewise
  constant in the boxes, so their exact derivative in the positions is 0
  (``TrackerConfig.histogram_gradient = "none"``, ``jaxsal tune``'s default). With
  ``"bilinear"`` a histogram's derivative is instead that of
  bilinear reads between the four pixels around each sample (a smoothed,
  straight-through derivative; the forward values are unchanged), so the
  gradient sees how moving a particle changes its weight. Either way the
  saliency weights and ``pft_sigma``, which enter only through binned maps
  (the bin of a pixel's value), get none;
* a ``sqrt`` of a histogram bin or of ``1 - BC`` has an infinite slope at 0;
  :func:`jaxsal.histogram.capped_sqrt` caps it below a floor, exact above
  (``1e-8``; ``1e-4`` with ``"bilinear"``, :func:`jaxsal.appearance.grad_floor`),
  so an empty bin gives a large finite derivative instead of ``inf``;
* the target models' infinite derivatives: the Bhattacharyya coefficient's
  ``sqrt(p_u q_u)`` at an empty model bin (``q_u = 0``) has an infinite
  derivative, which meets a zero one (``update_rate``'s, when the estimate's
  histogram is empty there too) as ``inf * 0 = NaN``; the cotangent of the
  models is made finite (non-finite entries set to 0) each time a step reads
  them, i.e. such a bin is held fixed;
* the ASVM (``svm_budget > 0``): its state is passed through
  :func:`jax.lax.stop_gradient` at every step, and so are its hyperparameters
  (``svm_C``, ``svm_gamma``, ``svm_l``, ``svm_saliency_weight``,
  ``svm_gradient_weight``, and ``neg_distance``, which places its training
  boxes): the SMO learning runs ``while`` loops, which have
  no reverse-mode rule, over discrete working-set choices. ``svm_weight``
  still gets its gradient through the decision value.

**What the gradient is, then.** With the key fixed (eq. 2's noise, the
resampling offsets) and the ancestors held, it is the exact derivative of the
loss wherever the forward pass takes the same discrete path, which is where
the loss is smooth: for the parameters that act on the log-weights only
(``lam``, ``lam_ring``, ``lam_contrast``, ...), and for the noise scales on
frames where moving a box does not change its histogram.
``tests/test_tune.py`` checks it against central differences there. It is
*not* the derivative of the tracker's loss in the position parameters
(``sigma_pos``, ``velocity``, less so ``sigma_scale``) on real footage: moving
a particle changes the pixels its histogram reads, a piecewise-constant
effect that is the main way those parameters act. With
``histogram_gradient = "none"`` the gradient does not see it at all (only
positions -> weighted mean -> loss, every particle's appearance frozen); with
``"bilinear"`` it sees the derivative of a smoothed version of it, which
agrees with key-averaged central differences at steps of 0.05-0.2 in the
unconstrained coordinates at least as well as the floor-read gradient
(experiments/results/tune_gradient_quality.md), not with one of 1e-3. Nor does it see a change of resampling
ancestors, of the model-update gate, or of the histogram the model update
reads at the estimate. A central difference of the true loss there is
dominated by these jumps (on a 6-frame clip: gradient -0.15, differences
from -0.20 to +1.2 for steps 1e-2 to 1e-3). This is where the chaos of a
particle filter defeats the gradient; ``experiments/results/tune.md``
measures what is left.

:func:`unreachable` finds, for a config and a list of names, the parameters
whose gradient is structurally zero (read off the gradient's jaxpr, no data
needed) and says why.

Example:
    >>> import jax, numpy as np
    >>> from jaxsal import presets, synthetic
    >>> from jaxsal.tune import loss
    >>> clip = synthetic.synthetic_clip(n_frames=5, height=48, width=64)
    >>> cfg, base = presets.preset("color", n_particles=8, grid=6)
    >>> fwd = loss.build(cfg, (48, 64), ["lam", "sigma_pos"])
    >>> prob = loss.problem(clip.frames, clip.boxes)
    >>> feats = jax.jit(fwd.features)(base, prob.frames)
    >>> kd = jax.random.key_data(jax.random.key(0))
    >>> u = np.zeros((2, 2), np.float32)               # two starts, unconstrained
    >>> (value, boxes), grad = jax.jit(fwd.value_and_grad)(u, kd, base, feats, prob)  # doctest: +SKIP
    >>> value.shape, boxes.shape, grad.shape  # doctest: +SKIP
    ((2,), (2, 5, 4), (2, 2))

(The last call compiles the gradient program, tens of seconds on a laptop CPU,
so the doctest run skips it; ``tests/test_tune.py`` runs the same.)
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike

from jaxsal import kernel
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.state import Features, TrackerState
from jaxsal.tracker import frame_keys
from jaxsal.tune.transforms import decode, with_values

__all__ = ["DISTANCE_WEIGHT", "HELD_BY_SVM", "Problem", "Forward", "problem", "frame_loss", "sequence_loss",
           "build", "unreachable"]

DISTANCE_WEIGHT = 1.0
# Held fixed (stop-gradient) whenever the config has an ASVM: they act only through its SMO learning.
HELD_BY_SVM = ("svm_C", "svm_gamma", "svm_l", "svm_saliency_weight", "svm_gradient_weight", "neg_distance")


class Problem(NamedTuple):
    """One sequence as the gradient program takes it.

    Attributes:
      frames: ``(T, H, W, 3)`` uint8 RGB (padded frames repeat the last one); only the features
        read them, so the gradient program may be given ``None`` here (it then depends on the
        frames' canvas, :func:`jaxsal.kernel.canvas`, not on their size).
      groundtruth: ``(T, 4)`` float32 OTB ``(x, y, w, h)``; row 0 is the start box.
      valid: ``(T,)`` bool, ``False`` on padding frames (no step, no loss).
    """

    frames: jax.Array
    groundtruth: jax.Array
    valid: jax.Array


def problem(frames: ArrayLike, groundtruth: ArrayLike, length: int | None = None) -> Problem:
    """A :class:`Problem` from ``(T, H, W, 3)`` frames and ``(T, 4)`` ground truth, padded to ``length`` frames
    (default ``T``) by repeating the last frame, so sequences of one size share a compiled program."""
    frames = np.asarray(frames)
    gt = np.asarray(groundtruth, np.float32)
    t = frames.shape[0]
    if frames.ndim != 4 or frames.shape[-1] != 3 or t < 2:
        raise ValueError(f"frames must be (T, H, W, 3) with T >= 2, got {frames.shape}")
    if gt.shape != (t, 4):
        raise ValueError(f"groundtruth must be ({t}, 4), got {gt.shape}")
    n = t if length is None else int(length)
    if n < t:
        raise ValueError(f"length {n} is shorter than the {t} frames")
    valid = np.arange(n) < t
    if n > t:
        frames = np.concatenate([frames, np.repeat(frames[-1:], n - t, axis=0)])
        gt = np.concatenate([gt, np.full((n - t, 4), np.nan, np.float32)])
    return Problem(frames, gt, valid)


def frame_loss(pred: ArrayLike, gt: ArrayLike, *, distance_weight: float = DISTANCE_WEIGHT) -> jax.Array:
    """Distance-IoU loss ``1 - IoU + w |dc|^2 / diag^2`` of OTB boxes ``(..., 4)`` ``(x, y, w, h)``, in ``[0, 2)``.

    Differentiable wherever the boxes have positive size; the IoU term is flat
    (0 gradient) when the boxes do not overlap, the distance term is not.

    >>> float(frame_loss([1.0, 1.0, 10.0, 10.0], [1.0, 1.0, 10.0, 10.0]))
    0.0
    >>> round(float(frame_loss([1.0, 1.0, 10.0, 10.0], [6.0, 1.0, 10.0, 10.0])), 4)  # IoU 1/3, |dc|^2 25, diag^2 325
    0.7436
    """
    p = jnp.asarray(pred, jnp.float32)
    g = jnp.asarray(gt, jnp.float32)
    p0, p1 = p[..., :2], p[..., :2] + p[..., 2:]
    g0, g1 = g[..., :2], g[..., :2] + g[..., 2:]
    wh = jnp.maximum(jnp.minimum(p1, g1) - jnp.maximum(p0, g0), 0.0)
    inter = wh[..., 0] * wh[..., 1]
    union = p[..., 2] * p[..., 3] + g[..., 2] * g[..., 3] - inter
    iou = inter / jnp.where(union > 0, union, 1.0)
    enc = jnp.maximum(p1, g1) - jnp.minimum(p0, g0)
    diag2 = jnp.sum(enc * enc, axis=-1)
    dc = (p0 + p1 - g0 - g1) * 0.5
    dist = jnp.sum(dc * dc, axis=-1) / jnp.where(diag2 > 0, diag2, 1.0)
    return 1.0 - iou + distance_weight * dist


def sequence_loss(boxes: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None, *,
                  distance_weight: float = DISTANCE_WEIGHT) -> jax.Array:
    """Mean :func:`frame_loss` over frames ``t >= 1`` that are ``valid`` and whose ground truth is valid
    (all four values ``> 0``; NaN rows are skipped, their loss never computed on NaN). ``(T, 4)`` -> ``()``."""
    b = jnp.asarray(boxes, jnp.float32)
    g = jnp.asarray(gt, jnp.float32)
    ok = jnp.all(g > 0, axis=-1) & (jnp.arange(g.shape[0]) >= 1)
    if valid is not None:
        ok = ok & jnp.asarray(valid, bool)
    g_safe = jnp.where(ok[:, None], g, b)  # an invalid row is compared with itself: loss 0, gradient 0
    per = jnp.where(ok, frame_loss(b, g_safe, distance_weight=distance_weight), 0.0)
    return jnp.sum(per) / jnp.maximum(jnp.sum(ok), 1).astype(jnp.float32)


def _hold(config: TrackerConfig, params: TrackerParams) -> TrackerParams:
    """``params`` with what the backward pass holds fixed passed through ``stop_gradient``."""
    if not config.svm_budget:
        return params
    return params._replace(**{n: lax.stop_gradient(getattr(params, n)) for n in HELD_BY_SVM})


@jax.custom_vjp
def _finite_cotangent(x: jax.Array) -> jax.Array:
    """The identity; its backward pass sets non-finite cotangent entries to 0 (see :func:`_hold_state`)."""
    return x


def _finite_fwd(x):
    return x, None


def _finite_bwd(_, g):
    return (jnp.where(jnp.isfinite(g), g, jnp.zeros_like(g)),)


_finite_cotangent.defvjp(_finite_fwd, _finite_bwd)


def _hold_state(state: TrackerState) -> TrackerState:
    """The carry as a step reads it: the ASVM held fixed, the target models' cotangents kept finite.

    The Bhattacharyya coefficient ``sum_u sqrt(p_u q_u)`` has an infinite
    derivative in ``q_u`` wherever ``q_u = 0`` (and ``rho = sqrt(1 - BC)`` at
    ``BC = 1``), and a model bin that is 0 and stays 0 (``q_u = h_u = 0``)
    then feeds ``inf * 0 = NaN`` into ``update_rate``'s gradient. Such an entry's
    cotangent is set to 0 (the bin is held where it is), forward values unchanged.
    """
    models = jax.tree_util.tree_map(
        lambda a: _finite_cotangent(a) if jnp.issubdtype(a.dtype, jnp.inexact) else a, state.models)
    state = state._replace(models=models)
    return state if state.svm is None else state._replace(svm=lax.stop_gradient(state.svm))


class Forward(NamedTuple):
    """The differentiable tracker of one config, frame size and list of tuned parameters (see :func:`build`).

    Attributes:
      kernel: the :class:`~jaxsal.kernel.Kernel` it runs.
      names: the tuned parameters, the columns of ``u``.
      features: ``(base, frames) -> (first, rest)``: frame 0's
        :class:`~jaxsal.state.Features` (motion against frame 1) and frames
        ``1..T-1``'s (leading ``T - 1``). No gradient: they depend only on
        ``pft_sigma``, which is not tuned by gradient.
      boxes: ``(key_data, params, feats, problem) -> (T, 4)`` OTB boxes, row 0
        the start box; differentiable in ``params``; checkpointed per step.
      loss: ``(u, key_data, base, feats, problem) -> (loss, boxes)`` with
        ``u`` the ``(n,)`` unconstrained values of ``names``.
      value_and_grad: ``loss`` and its gradient for ``S`` starts ``u (S, n)``:
        ``((loss (S,), boxes (S, T, 4)), grad (S, n))``.
    """

    kernel: kernel.Kernel
    names: tuple[str, ...]
    features: Callable[..., tuple[Features, Features]]
    boxes: Callable[..., jax.Array]
    loss: Callable[..., tuple[jax.Array, jax.Array]]
    value_and_grad: Callable[..., tuple[tuple[jax.Array, jax.Array], jax.Array]]


def _features(k: kernel.Kernel, base: TrackerParams, frames: jax.Array) -> tuple[Features, Features]:
    frames = jnp.asarray(frames)
    # As jaxsal.tracker.track: frame 0's motion is |I_1 - I_0|, later frames' against the frame before.
    first = jax.tree_util.tree_map(lambda a: a[0], k.features(base, frames[:1], k.intensity(frames[1])))
    rest = k.features(base, frames[1:], first.intensity)
    return lax.stop_gradient(first), lax.stop_gradient(rest)


def _boxes(k: kernel.Kernel, remat: bool, key_data: jax.Array, params: TrackerParams, feats, prob: Problem) -> jax.Array:
    key = jax.random.wrap_key_data(key_data)
    params = _hold(k.config, params)
    first, rest = feats
    state = k.init(jax.random.fold_in(key, 0), params, first, prob.groundtruth[0])
    n = prob.groundtruth.shape[0] - 1
    keys = frame_keys(key, 1, n)

    def body(s, inp):
        kk, f, v = inp
        s = _hold_state(s)
        s2, info = k.step(kk, params, s, f)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(v, a, b), s2, s), info.box

    if remat:
        body = jax.checkpoint(body)
    _, boxes = lax.scan(body, state, (keys, rest, prob.valid[1:]))
    return jnp.concatenate([kernel.initial_info(k.config, state).box[None], boxes], axis=0)


def _loss(k, remat, names, distance_weight, u, key_data, base, feats, prob):
    params = with_values(base, names, decode(names, u))
    boxes = _boxes(k, remat, key_data, params, feats, prob)
    return sequence_loss(boxes, prob.groundtruth, prob.valid, distance_weight=distance_weight), boxes


def build(config: TrackerConfig, frame_hw: tuple[int, int], names: Sequence[str], *,
          distance_weight: float = DISTANCE_WEIGHT, remat: bool = True) -> Forward:
    """The :class:`Forward` functions (pure, traceable) for ``config`` on ``(H, W)`` frames, tuning ``names``.

    Args:
      config: static :class:`~jaxsal.config.TrackerConfig`.
      frame_hw: ``(H, W)``.
      names: the tuned :class:`~jaxsal.params.TrackerParams` fields (the columns of ``u``;
        :mod:`jaxsal.tune.transforms` maps them to their ranges).
      distance_weight: weight of the DIoU centre-distance term (0: ``1 - IoU`` only).
      remat: checkpoint each step (memory ``O(T)`` carries instead of ``O(T)`` steps' internals).
    """
    names = tuple(names)
    for n in names:
        if n not in TrackerParams._fields:
            raise ValueError(f"unknown parameter {n!r}")
    k = kernel.build(config, frame_hw)
    loss = functools.partial(_loss, k, bool(remat), names, float(distance_weight))
    vg = jax.vmap(jax.value_and_grad(loss, has_aux=True), in_axes=(0, None, None, None, None))
    return Forward(k, names, functools.partial(_features, k), functools.partial(_boxes, k, bool(remat)), loss, vg)


# --------------------------------------------------------------------------- reachability

_WHY = {
    **dict.fromkeys(("pft_sigma", "w_color", "w_intensity", "w_motion"),
                    "it acts only through the binned saliency map (histogram bins are integers: no gradient)"),
    **dict.fromkeys(("update_max_rho", "resample_ess", "lost_below", "learn_min_conf", "redetect_below", "redetect_margin"),
                    "it is the threshold of a discrete decision, which the gradient holds fixed"),
    **dict.fromkeys(HELD_BY_SVM, "it shapes the ASVM's learning, which the gradient holds fixed (stop-gradient)"),
}


def _why(config: TrackerConfig, name: str) -> str:
    return _WHY.get(name, f"this tracker does not use it (likelihood={config.likelihood!r}, ring={config.ring:g}, "
                          f"surround={config.surround:g}, gradient_bins={config.gradient_bins}, cf_size={config.cf_size}, "
                          f"svm_budget={config.svm_budget}, redetect_candidates={config.redetect_candidates})")


@functools.lru_cache(maxsize=32)
def _structural_zeros(config: TrackerConfig, names: tuple[str, ...]) -> tuple[str, ...]:
    from jax.extend.core import Literal

    hw = (48, 64)
    fwd = build(config, hw, names)
    # NumPy scalars and abstract shapes only: this runs before `jax.distributed.initialize` in `jaxsal tune
    # --distributed`, so it must not start the XLA backend (a jnp array or a concrete PRNG key would).
    base = TrackerParams(*(np.float32(v) for v in TrackerParams()))

    def f(values, key_data, frames, gt, valid):
        params = base._replace(**dict(zip(names, values)))  # one input per name: no stack that would join their gradients
        prob = Problem(frames, gt, valid)
        return sequence_loss(fwd.boxes(key_data, params, fwd.features(base, frames), prob), gt, valid)

    kd = jax.eval_shape(lambda: jax.random.key_data(jax.random.key(0)))
    args = (tuple(jax.ShapeDtypeStruct((), jnp.float32) for _ in names), jax.ShapeDtypeStruct(kd.shape, kd.dtype),
            jax.ShapeDtypeStruct((4, *hw, 3), jnp.uint8), jax.ShapeDtypeStruct((4, 4), jnp.float32),
            jax.ShapeDtypeStruct((4,), jnp.bool_))
    closed = jax.make_jaxpr(jax.grad(f))(*args)
    # A gradient that depends on no input is the constant 0 that JAX writes for a structural zero.
    live = set(closed.jaxpr.invars)
    for eqn in closed.jaxpr.eqns:
        if any(not isinstance(a, Literal) and a in live for a in eqn.invars):
            live.update(eqn.outvars)
    return tuple(n for n, o in zip(names, closed.jaxpr.outvars) if isinstance(o, Literal) or o not in live)


def unreachable(config: TrackerConfig, names: Sequence[str]) -> dict[str, str]:
    """The parameters among ``names`` whose gradient is always 0 for this config, each with the reason.

    Two checks: the gradient's jaxpr (traced on abstract frames, nothing
    compiled or run) shows which gradients do not depend on any input (a
    structural zero: the parameter reaches the loss only through comparisons,
    integer bins, held-fixed state, or not at all); and eq. 10's term that
    ``likelihood="color"`` (``alpha = 0``) or ``"saliency"`` (``alpha = 1``) switches off
    gets a numerical 0 (``lam_saliency`` resp. ``lam``).

    Returns:
      ``{name: reason}`` for the unreachable names (empty when all are reachable).

    >>> from jaxsal import presets
    >>> cfg, _ = presets.preset("color", n_particles=8)
    >>> sorted(unreachable(cfg, ["lam", "lam_saliency", "resample_ess"]))
    ['lam_saliency', 'resample_ess']
    """
    names = tuple(names)
    out = {n: _why(config, n) for n in _structural_zeros(config, names)}
    off = {"color": ("lam_saliency", "eq. 10's saliency term is off (alpha = 0 for likelihood='color')"),
           "saliency": ("lam", "eq. 10's colour term is off (alpha = 1 for likelihood='saliency')")}.get(config.likelihood)
    if off is not None and off[0] in names and not config.single_lambda:
        out.setdefault(off[0], off[1])
    return {n: out[n] for n in names if n in out}
