"""Parameter search by gradient: optax through the differentiable tracker (issue 16).

The tracker is pure JAX, so with its discrete choices held fixed the
per-frame estimate is a differentiable function of the float parameters.

* :mod:`~jaxsal.tune.loss`: the smooth tracking loss (Distance-IoU of the
  estimate against the ground truth), the differentiable, checkpointed forward
  pass (``jax.grad`` through ``lax.scan`` over the kernel's own ``step``), what
  is held fixed, and :func:`~jaxsal.tune.loss.unreachable` (the parameters the
  gradient cannot reach in a config, and why).
* :mod:`~jaxsal.tune.transforms`: unconstrained coordinates of
  :data:`~jaxsal.params.PARAM_RANGES` (log for half-lines, logit for intervals).
* :mod:`~jaxsal.tune.descent`: :func:`search`, optax over ``S`` vmapped starts,
  minibatches of sequences, the best iterate by true OTB AUC, NaN handling,
  resumable, optionally from the best ``screen_top`` of a scored pool of starts;
  :func:`value_and_grad`, its compiled gradient program on one sequence for
  ``S`` starts at once; :mod:`~jaxsal.tune.cv`: :func:`cross_validate_search`, the
  sweep's sequence folds with one search per fold.

A config's ``histogram_gradient`` (:class:`~jaxsal.config.TrackerConfig`)
says how the box histograms are differentiated: ``"none"`` (``floor`` reads:
the position parameters see only positions -> weighted mean) or
``"bilinear"`` (the derivative of bilinear reads, so they also see how moving a
particle changes its weight; the tracker's values are the same; ~4x the cost
of a gradient). The library takes the config as given; ``jaxsal tune`` keeps
``"none"`` unless told ``--histogram-gradient bilinear``: on real footage the
bilinear one fits the training targets as well but is no better held out
(experiments/results/tune.md).

The command line is ``jaxsal tune`` (:mod:`jaxsal.cli.tune`); what the
gradient buys against random search is measured in
``experiments/results/tune.md``.

Example:
    >>> from jaxsal import presets, tune
    >>> cfg, _ = presets.preset("color", n_particles=8)
    >>> tune.check_names(cfg, ["lam", "sigma_pos"])
    ('lam', 'sigma_pos')
"""

from jaxsal.tune.cv import TuneCV, cross_validate_search
from jaxsal.tune.descent import (
    Cost,
    Gradients,
    Iterate,
    SearchResult,
    TuneError,
    check_names,
    first_frames,
    random_starts,
    search,
    value_and_grad,
)
from jaxsal.tune.loss import Forward, Problem, build, frame_loss, problem, sequence_loss, unreachable
from jaxsal.tune.transforms import decode, encode

__all__ = [
    "Cost",
    "Forward",
    "Gradients",
    "Iterate",
    "Problem",
    "SearchResult",
    "TuneCV",
    "TuneError",
    "build",
    "check_names",
    "cross_validate_search",
    "decode",
    "encode",
    "first_frames",
    "frame_loss",
    "problem",
    "random_starts",
    "search",
    "sequence_loss",
    "unreachable",
    "value_and_grad",
]
