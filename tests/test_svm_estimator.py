"""ASVMClassifier (one-vs-one streams of Algorithm 2 rounds) against sklearn SVC, and pieces = whole."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.datasets import make_blobs, make_classification
from sklearn.svm import SVC

from jaxsal import svm
from jaxsal.svm import estimator


def _binary(n=250, seed=7):
    X, y = make_classification(n, 5, n_informative=3, n_redundant=0, flip_y=0.1, class_sep=0.8, random_state=seed)
    return (X - X.mean(0)) / X.std(0), y


def test_pieces_equal_the_whole_binary():
    """Defect 1: 25 partial_fit calls of 10 samples give the model of one fit on the 250.

    With the old code each call ended with up to 31 empty padding rounds that raised every
    non-SV's r and purged them (l = 20): the pieces model kept far fewer samples."""
    X, y = _binary()
    kw = dict(kernel="linear", C=10.0, budget=256, l=20, round_size=1)
    whole = svm.ASVMClassifier(**kw).fit(X, y)
    parts = svm.ASVMClassifier(**kw)
    for i in range(0, 250, 10):
        parts.partial_fit(X[i:i + 10], y[i:i + 10], classes=[0, 1])
    np.testing.assert_array_equal(parts.n_kept_, whole.n_kept_)
    np.testing.assert_array_equal(parts.n_support_, whole.n_support_)
    np.testing.assert_array_equal(np.asarray(parts.stream_states_.r), np.asarray(whole.stream_states_.r))
    np.testing.assert_allclose(parts.decision_function(X), whole.decision_function(X), atol=1e-5)
    assert int(whole.n_kept_[0]) < 250  # Algorithm 2 did remove samples


MULTI = dict(kernel="rbf", C=5.0, gamma=0.3, budget=64, l=3, round_size=8)  # one compilation for 3 tests


def test_pieces_equal_the_whole_multiclass():
    """Three classes, rounds of 8 samples of each pair's stream: a pair's incomplete round waits
    for the next call, so arbitrary cuts give the whole stream's rounds."""
    X, y = make_blobs(90, centers=3, n_features=3, cluster_std=2.0, random_state=1)
    whole = svm.ASVMClassifier(**MULTI).fit(X, y)
    parts = svm.ASVMClassifier(**MULTI)
    for a, b in [(0, 7), (7, 30), (30, 31), (31, 66), (66, 90)]:
        parts.partial_fit(X[a:b], y[a:b], classes=[0, 1, 2])
    np.testing.assert_array_equal(parts.n_kept_, whole.n_kept_)
    np.testing.assert_array_equal(np.asarray(parts.stream_states_.active), np.asarray(whole.stream_states_.active))
    np.testing.assert_allclose(parts.decision_function(X), whole.decision_function(X), atol=1e-4)
    np.testing.assert_array_equal(parts.predict(X), whole.predict(X))


def test_classifier_matches_svc_multiclass():
    X, y = make_blobs(150, centers=3, n_features=2, cluster_std=2.5, random_state=0)
    Xtr, ytr, Xte = X[:90], y[:90], X[90:]
    # budget and round size as the class docstring's example: the same compiled program
    clf = svm.ASVMClassifier(kernel="rbf", C=1.0, gamma=0.2, budget=64, l=np.inf, tol=1e-4).fit(Xtr, ytr)
    ref = SVC(kernel="rbf", C=1.0, gamma=0.2, tol=1e-7).fit(Xtr, ytr)
    assert np.mean(clf.predict(Xte) == ref.predict(Xte)) >= 0.98
    np.testing.assert_allclose(clf.decision_function(Xte), ref.decision_function(Xte), atol=0.02)
    assert clf.decision_function(Xte).shape == (60, 3)
    assert clf.get_params()["C"] == 1.0 and clf.get_params()["round_size"] == 64
    assert clf.set_params(C=2.0).C == 2.0
    with pytest.raises(ValueError):
        clf.set_params(batch=3)


def test_classifier_partial_fit_binary_stream():
    X, y = make_blobs(120, centers=2, n_features=4, cluster_std=3.0, random_state=4)
    clf = svm.ASVMClassifier(kernel="linear", C=1.0, budget=64, l=4, round_size=5)
    with pytest.raises(ValueError):
        clf.partial_fit(X[:10], y[:10])
    for i in range(0, 120, 30):
        clf.partial_fit(X[i:i + 30], y[i:i + 30], classes=[0, 1])
    ref = SVC(kernel="linear", C=1.0).fit(X, y)
    assert clf.score(X, y) >= ref.score(X, y) - 0.05
    dec = clf.decision_function(X)
    assert dec.shape == (120,)
    np.testing.assert_array_equal(clf.predict(X), np.where(dec > 0, 1, 0))
    assert int(clf.n_kept_[0]) <= 64 and int(clf.n_support_[0]) > 0
    with pytest.raises(ValueError):
        svm.ASVMClassifier(round_size=0).fit(X, y)
    with pytest.raises(ValueError):
        svm.ASVMClassifier(budget=8, round_size=16).fit(X, y)


def test_partial_fit_compiles_once_per_shape():
    X, y = make_blobs(200, centers=3, n_features=3, cluster_std=2.0, random_state=2)
    clf = svm.ASVMClassifier(**MULTI)
    clf.partial_fit(X[:20], y[:20], classes=[0, 1, 2])
    n0 = estimator._advance._cache_size()
    for i in range(20, 200, 20):
        clf.partial_fit(X[i:i + 20], y[i:i + 20])
    assert estimator._advance._cache_size() == n0  # same bucketed shapes: no recompilation


def test_grid_vmaps_over_params():
    """stream_pairs under vmap over (C, gamma, l) equals one call per configuration."""
    X, y = make_blobs(40, centers=2, n_features=2, cluster_std=2.5, random_state=3)
    pairs = [(0, 1)]
    k = 4
    Xs, ys, ms, (Xp, yp, npd) = svm.pair_rounds(X.astype(np.float32), y, pairs, k)
    mp = np.arange(k)[None, :] < npd[:, None]
    states = jax.tree.map(lambda a: jnp.broadcast_to(a, (1,) + a.shape), svm.init(48, 2))
    grid = svm.SVMParams(C=jnp.array([0.5, 5.0, 50.0]), gamma=jnp.array([0.1, 0.5, 2.0]),
                         l=jnp.array([2.0, 4.0, jnp.inf]), tol=jnp.full(3, 1e-3))

    def run(p):
        _, model = svm.stream_pairs(states, Xs, ys, ms, Xp, yp, mp, p, kernel="rbf", n_iter=100,
                                    final_iter=200, round_size=k, early_exit=True)
        return svm.decision_pairs(model, p, X.astype(np.float32), kernel="rbf")

    vm = np.asarray(jax.jit(jax.vmap(run))(grid))
    one = jax.jit(run)
    for g in range(3):
        np.testing.assert_allclose(vm[g], np.asarray(one(jax.tree.map(lambda a, g=g: a[g], grid))), atol=1e-4)


def test_pair_rounds_carries_the_incomplete_round():
    X = np.arange(10, dtype=np.float32)[:, None]
    code = np.array([0, 1, 0, 2, 1, 0, 0, 1, 2, 0])
    pairs = [(0, 1), (0, 2), (1, 2)]
    Xs, ys, ms, (Xp, yp, npd) = svm.pair_rounds(X, code, pairs, 3)
    # pair (0, 1) has 8 samples: 2 rounds of 3, 2 waiting
    assert ms[0].sum() == 6 and npd[0] == 2
    np.testing.assert_array_equal(Xs[0, :6, 0], [0, 1, 2, 4, 5, 6])
    np.testing.assert_array_equal(Xp[0, :2, 0], [7, 9])
    np.testing.assert_array_equal(ys[0, :6], [1, -1, 1, -1, 1, 1])
    Xs2, _, ms2, (_, _, npd2) = svm.pair_rounds(X[:1] + 100, np.array([1]), pairs, 3, (Xp, yp, npd))
    np.testing.assert_array_equal(Xs2[0, :3, 0], [7, 9, 100])  # waiting samples first
    assert ms2[0].sum() == 3 and npd2[0] == 0
