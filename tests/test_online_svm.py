"""The exact incremental/decremental SVM equals a batch SVC after every step."""

import numpy as np
import pytest
from sklearn.datasets import make_blobs, make_classification
from sklearn.svm import SVC

from jaxsal.svm.online import IncrementalSVM, OnlineSVC


def _batch(K, y, C):
    ref = SVC(kernel="precomputed", C=C, tol=1e-9).fit(K, y)
    coef = np.zeros(len(y))
    coef[ref.support_] = ref.dual_coef_[0]
    return ref, coef, 0.5 * coef @ K @ coef - np.abs(coef).sum()


def _check_against_batch(m, X, y, C, rows):
    K = m._k(X[rows], X[rows])
    ref, coef, obj = _batch(K, y[rows], C)
    np.testing.assert_allclose(m.dual_objective(), obj, rtol=1e-6, atol=1e-9)
    alpha = m.alpha[: m.n][m.alive[: m.n]]
    np.testing.assert_allclose(alpha, np.abs(coef), atol=1e-5)
    # KKT of the exact solution: g = y f - 1 >= 0 at a = 0, <= 0 at a = C, = 0 between.
    f = m.decision_function(X[rows])
    g = y[rows] * f - 1
    tol = 1e-6
    assert np.all(g[alpha <= 0] >= -tol)
    assert np.all(g[alpha >= C] <= tol)
    free = (alpha > 1e-6) & (alpha < C - 1e-6)
    np.testing.assert_allclose(g[free], 0.0, atol=1e-6)
    if free.any():  # b is unique: decision values equal libsvm's
        np.testing.assert_allclose(f, ref.decision_function(K), atol=1e-5)


@pytest.mark.parametrize("kernel,gamma", [("linear", 1.0), ("rbf", 0.5)])
def test_every_addition_matches_batch_svc(kernel, gamma):
    X, y = make_classification(50, 4, n_informative=3, n_redundant=0, flip_y=0.1, random_state=3)
    y = np.where(y > 0, 1.0, -1.0)
    C = 1.0
    m = IncrementalSVM(C=C, kernel=kernel, gamma=gamma)
    for t in range(len(X)):
        m.add(X[t], y[t])
        rows = np.arange(t + 1)
        if np.unique(y[rows]).size == 2:
            _check_against_batch(m, X, y, C, rows)
    assert m.n_support > 0


def test_decrement_matches_batch_on_remaining():
    X, y = make_classification(40, 3, n_informative=2, n_redundant=0, flip_y=0.1, random_state=5)
    y = np.where(y > 0, 1.0, -1.0)
    m = IncrementalSVM(C=2.0, kernel="rbf", gamma=0.7).fit(X, y)
    removed = []
    # Remove support vectors first: the non-trivial decrements.
    order = np.argsort(-m.alpha[: m.n])[:6]
    for c in order:
        m.remove(c)
        removed.append(c)
        rows = np.setdiff1d(np.arange(len(X)), removed)
        _check_against_batch(m, X, y, 2.0, rows)


def test_duplicates_and_large_C_do_not_break():
    rng = np.random.default_rng(0)
    X = np.repeat(rng.normal(size=(10, 2)), 3, axis=0)
    y = np.where(X[:, 0] + 0.3 * rng.normal(size=30) > 0, 1.0, -1.0)
    m = IncrementalSVM(C=100.0, kernel="linear").fit(X, y)
    f = m.decision_function(X)
    assert np.all(np.isfinite(f))
    K = X @ X.T
    _, _, obj = _batch(K, y, 100.0)
    np.testing.assert_allclose(m.dual_objective(), obj, rtol=1e-4)


def test_ovo_wrapper_matches_svc_predictions():
    X, y = make_blobs(60, centers=3, cluster_std=2.0, random_state=0)
    clf = OnlineSVC(C=1.0, kernel="rbf", gamma=0.3).fit(X, y)
    ref = SVC(C=1.0, kernel="rbf", gamma=0.3, tol=1e-9).fit(X, y)
    assert np.mean(clf.predict(X) == ref.predict(X)) >= 0.98
