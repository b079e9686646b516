"""ASVM: the paper's adaptive incremental/decremental SVM (§2, Algorithm 2).

* :mod:`jaxsal.svm.core`: the traced kernel (pure JAX, jit / vmap / scan):
  ``SVMParams``, ``SVMState``, ``init``, ``add_samples`` (Step 2),
  ``fit_steps`` (retraining, SMO), ``prune`` (Steps 1 and 3), ``round``,
  ``stream`` (Step 4), ``decision_function``, ``feature_distance`` (§3 (3)).
* :mod:`jaxsal.svm.estimator`: ``ASVMClassifier``, an sklearn-style
  one-vs-one classifier whose ``fit`` / ``partial_fit`` are one compiled
  call each, and its traced body ``stream_pairs``.
* :mod:`jaxsal.svm.online`: the exact Cauwenberghs-Poggio incremental SVM in
  NumPy, the paper's "Online" baseline (reference [12]).

Example:
    >>> import jax.numpy as jnp
    >>> from jaxsal import svm
    >>> p = svm.SVMParams(C=10.0, gamma=1.0, l=4.0, tol=1e-3)
    >>> s = svm.init(16, 1)
    >>> s = svm.round(s, jnp.array([[-1.0], [1.0], [3.0]]), jnp.array([-1, 1, 1]), p, kernel="linear", n_iter=50)
    >>> [int(v) for v in jnp.sign(svm.decision_function(s, p, jnp.array([[-2.0], [2.0]]), kernel="linear"))]
    [-1, 1]
"""

from jaxsal.svm.core import (
    SVMParams,
    SVMState,
    add_samples,
    decision_function,
    dual_objective,
    feature_distance,
    fit_steps,
    init,
    kernel_matrix,
    kkt_gap,
    prune,
    round,  # noqa: A004
    stream,
    support_mask,
)
from jaxsal.svm.estimator import ASVMClassifier, decision_pairs, ovo_vote, pair_rounds, stream_pairs
from jaxsal.svm.online import IncrementalSVM, OnlineSVC

__all__ = [
    "SVMParams",
    "SVMState",
    "init",
    "kernel_matrix",
    "add_samples",
    "fit_steps",
    "prune",
    "round",
    "stream",
    "decision_function",
    "feature_distance",
    "dual_objective",
    "support_mask",
    "kkt_gap",
    "ASVMClassifier",
    "pair_rounds",
    "stream_pairs",
    "decision_pairs",
    "ovo_vote",
    "IncrementalSVM",
    "OnlineSVC",
]
