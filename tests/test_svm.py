"""ASVM core (Algorithm 2) against sklearn SVC, NumPy references and hand-worked streams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.datasets import make_classification
from sklearn.svm import SVC

from jaxsal import svm

KERNELS = [("linear", 1.0), ("rbf", 0.3)]


def _data(n=160, d=5, seed=0):
    X, y = make_classification(n, d, n_informative=3, n_redundant=0, flip_y=0.05,
                               class_sep=1.0, random_state=seed)
    return X.astype(np.float32), np.where(y > 0, 1.0, -1.0).astype(np.float32)


def _sk_objective(K, y, C):
    ref = SVC(kernel="precomputed", C=C, tol=1e-7).fit(K, y)
    coef = np.zeros(len(y))
    coef[ref.support_] = ref.dual_coef_[0]
    return ref, 0.5 * coef @ K @ coef - np.abs(coef).sum()


_fit = jax.jit(svm.fit_steps, static_argnames=("kernel", "n_iter", "early_exit"))
_add = jax.jit(svm.add_samples, static_argnames=("kernel",))
_rnd = jax.jit(svm.round, static_argnames=("kernel", "n_iter", "early_exit"))
_dec = jax.jit(svm.decision_function, static_argnames=("kernel",))
_stream = jax.jit(svm.stream, static_argnames=("kernel", "n_iter", "round_size", "early_exit"))


def _grad_np(s, p, kernel):
    """G = y (K (alpha y)) - 1 on the active samples, from scratch in float64."""
    act = np.asarray(s.active)
    X, y, a = np.asarray(s.X, np.float64), np.asarray(s.y, np.float64), np.asarray(s.alpha, np.float64)
    K = np.asarray(svm.kernel_matrix(p, X, X, kernel=kernel), np.float64)
    return np.where(act, y * (K @ np.where(act, a * y, 0.0)) - 1.0, 0.0)


@pytest.mark.parametrize("kernel,gamma", KERNELS)
def test_converged_dual_matches_sklearn(kernel, gamma):
    X, y = _data()
    Xtr, ytr, Xte = X[:100], y[:100], X[100:]
    p = svm.SVMParams(C=1.0, gamma=gamma, l=jnp.inf, tol=1e-4)
    s = _add(svm.init(128, X.shape[1]), Xtr, ytr, p, kernel=kernel)
    s = _fit(s, p, kernel=kernel, n_iter=3000, early_exit=True)
    assert float(svm.kkt_gap(s, p)) <= 1e-4  # converged before the cap
    K = np.asarray(svm.kernel_matrix(p, Xtr, Xtr, kernel=kernel), np.float64)
    ref, obj = _sk_objective(K, ytr, 1.0)
    np.testing.assert_allclose(float(svm.dual_objective(s)), obj, rtol=1e-3)
    np.testing.assert_allclose(float(jnp.sum(s.alpha * s.y)), 0.0, atol=1e-4)
    np.testing.assert_allclose(np.asarray(s.grad), _grad_np(s, p, kernel), atol=2e-3)
    Kte = np.asarray(svm.kernel_matrix(p, Xte, Xtr, kernel=kernel), np.float64)
    ours = np.asarray(svm.decision_function(s, p, Xte, kernel=kernel))
    theirs = ref.decision_function(Kte)
    assert np.mean(np.sign(ours) == np.sign(theirs)) >= 0.99
    np.testing.assert_allclose(ours, theirs, atol=2e-2)


def test_bias_when_every_sv_is_at_the_bound():
    """Defect 2: with no free SV, rho is the midpoint of libsvm's KKT interval
    [max_L yG, min_U yG], U = {a = 0, y = +1} u {a = C, y = -1}, L = the rest."""
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(1.0, 1.0, (20, 2)), rng.normal(-1.0, 1.0, (20, 2))]).astype(np.float32)
    y = np.repeat([1.0, -1.0], 20).astype(np.float32)
    C = 0.002  # small enough that every sample is inside the margin: a = C for all
    p = svm.SVMParams(C=C, gamma=1.0, l=jnp.inf, tol=1e-6)
    s = _fit(_add(svm.init(48, 2), X, y, p, kernel="linear"), p, kernel="linear", n_iter=500, early_exit=True)
    a = np.asarray(s.alpha)[np.asarray(s.active)]
    np.testing.assert_allclose(a, C, rtol=1e-5)  # every SV at the bound: the fallback branch
    yg = (np.asarray(s.y) * _grad_np(s, p, "linear"))[np.asarray(s.active)]
    ya = np.asarray(s.y)[np.asarray(s.active)]
    # all at a = C: y = -1 bounds rho from above, y = +1 from below
    lb, ub = yg[ya > 0].max(), yg[ya < 0].min()
    assert lb <= float(s.rho) + 1e-6 and float(s.rho) <= ub + 1e-6
    np.testing.assert_allclose(float(s.rho), 0.5 * (lb + ub), atol=1e-5)
    ref = SVC(kernel="linear", C=C, tol=1e-6).fit(X, y)
    np.testing.assert_allclose(float(s.rho), -float(ref.intercept_[0]), atol=1e-4)
    Q = rng.normal(size=(30, 2)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(_dec(s, p, Q, kernel="linear")), ref.decision_function(Q), atol=1e-4)


def test_algorithm2_hand_worked_stream():
    """1-D, linear kernel, C = 10 (hard margin here), l = 2.

    round 1: add -1(-), +1(+): w = 1, b = 0, both SVs (alpha = 1/2): T holds no
             non-SV, so Step 1 is not done yet; nothing is counted.
    round 2: add 3(+): f(3) = 3 > 1, non-SV. T now holds SVs and a non-SV: Step 1,
             r = l(x): r(3) = 1, r(-1) = r(1) = 0.
    round 3: add -4(-): r(3) = 2 >= l -> 3 leaves; r(-4) = 0 (fresh).
    round 4: add 0.5(+): margin now between -1 and 0.5: w = 4/3, b = 1/3,
             alpha = 8/9 each; +1 is no longer an SV: r(1) = 1; r(-4) = 1.
    round 5: add -6(-): r(1) = 2, r(-4) = 2 -> both leave; kept: -6, -1, 0.5.
    """
    p = svm.SVMParams(C=10.0, gamma=1.0, l=2.0, tol=1e-6)
    s = svm.init(8, 1)

    def step(s, xs, ys):
        return _rnd(s, np.array(xs, np.float32)[:, None], np.array(ys, np.float32), p,
                    kernel="linear", n_iter=50)

    def view(s):
        act = np.asarray(s.active)
        x = np.asarray(s.X[:, 0])[act]
        order = np.argsort(x)
        return (x[order], np.asarray(s.r)[act][order], np.asarray(s.alpha)[act][order])

    def wb(s):
        f = np.asarray(svm.decision_function(s, p, jnp.array([[0.0], [1.0]]), kernel="linear"))
        return f[1] - f[0], f[0]

    s = step(s, [-1.0, 1.0], [-1, 1])
    x, r, a = view(s)
    np.testing.assert_array_equal(x, [-1, 1])
    np.testing.assert_array_equal(r, [0, 0])
    np.testing.assert_allclose(a, [0.5, 0.5], atol=1e-5)
    np.testing.assert_allclose(wb(s), (1.0, 0.0), atol=1e-5)
    assert not bool(s.started)

    s = step(s, [3.0], [1])
    x, r, a = view(s)
    np.testing.assert_array_equal(x, [-1, 1, 3])
    np.testing.assert_array_equal(r, [0, 0, 1])
    assert a[2] == 0.0 and bool(s.started)

    s = step(s, [-4.0], [-1])
    x, r, _ = view(s)
    np.testing.assert_array_equal(x, [-4, -1, 1])
    np.testing.assert_array_equal(r, [0, 0, 0])

    s = step(s, [0.5], [1])
    x, r, a = view(s)
    np.testing.assert_array_equal(x, [-4, -1, 0.5, 1])
    np.testing.assert_array_equal(r, [1, 0, 0, 1])
    np.testing.assert_allclose(a, [0, 8 / 9, 8 / 9, 0], atol=1e-5)
    np.testing.assert_allclose(wb(s), (4 / 3, 1 / 3), atol=1e-5)

    s = step(s, [-6.0], [-1])
    x, r, _ = view(s)
    np.testing.assert_array_equal(x, [-6, -1, 0.5])
    np.testing.assert_array_equal(r, [0, 0, 0])
    np.testing.assert_allclose(wb(s), (4 / 3, 1 / 3), atol=1e-5)
    assert int(s.active.sum()) == 3


def test_one_class_opening_keeps_its_samples():
    """Defect 3: a stream that opens with l + 1 samples of one class keeps them until
    Step 1 (T holds SVs and non-SVs): here 0.5 becomes the positive SV."""
    p = svm.SVMParams(C=10.0, gamma=1.0, l=2.0, tol=1e-6)
    X = np.array([[0.5], [2.0], [3.0], [-1.0]], np.float32)
    y = np.array([1.0, 1.0, 1.0, -1.0], np.float32)
    s = _stream(svm.init(8, 1), X, y, p, kernel="linear", n_iter=50)
    assert sorted(np.asarray(s.X[:, 0])[np.asarray(s.active)].tolist()) == [-1.0, 0.5, 2.0, 3.0]
    ref = SVC(kernel="linear", C=10.0, tol=1e-6).fit(X, y)
    Q = np.linspace(-2, 4, 13, dtype=np.float32)[:, None]
    np.testing.assert_allclose(np.asarray(_dec(s, p, Q, kernel="linear")), ref.decision_function(Q), atol=1e-4)
    np.testing.assert_array_equal(np.asarray(s.r)[np.asarray(s.active)][np.argsort(np.asarray(s.X[:, 0])[np.asarray(s.active)])],
                                  [0, 0, 1, 1])  # Step 1: r = l(x)


def test_empty_round_is_no_round():
    """Defect 1: a round that adds nothing leaves the state as it is, bit for bit
    (no retraining, no r counting, no removal), so padded streams equal unpadded ones."""
    X, y = _data(48, 3, seed=3)
    p = svm.SVMParams(C=1.0, gamma=0.5, l=2.0, tol=1e-3)
    first = np.arange(48) < 24
    s = _stream(svm.init(64, 3), X, y, p, kernel="rbf", n_iter=30, round_size=4, mask=first)
    e = _rnd(s, X[24:28], y[24:28], p, kernel="rbf", n_iter=30, mask=jnp.zeros(4, bool))
    for f, a, b in zip(svm.SVMState._fields, s, e):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f)
    np.testing.assert_array_equal(np.asarray(svm.prune(s, p, added=False).r), np.asarray(s.r))
    # the same stream with empty rounds between and after the real ones
    Xp = np.zeros((96, 3), np.float32)
    yp = np.ones(96, np.float32)
    mp = np.zeros(96, bool)
    rows = np.concatenate([np.arange(r * 8, r * 8 + 4) for r in range(12)])  # every other round empty
    Xp[rows], yp[rows], mp[rows] = X, y, True
    a = _stream(svm.init(64, 3), X, y, p, kernel="rbf", n_iter=30, round_size=4, mask=np.ones(48, bool))
    b = _stream(svm.init(64, 3), Xp, yp, p, kernel="rbf", n_iter=30, round_size=4, mask=mp)
    for f in ("alpha", "r", "active", "rho", "t"):
        np.testing.assert_allclose(np.asarray(getattr(a, f), float), np.asarray(getattr(b, f), float), atol=1e-6,
                                   err_msg=f)


def _round4(s, xs, ys, p, n_iter=50):
    """A round of up to 4 samples, padded and masked (one compiled shape)."""
    k = len(xs)
    X = np.zeros((4, 1), np.float32)
    y = np.ones(4, np.float32)
    X[:k, 0], y[:k] = xs, ys
    return _rnd(s, X, y, p, kernel="linear", n_iter=n_iter, mask=np.arange(4) < k)


def test_full_buffer_eviction_order():
    p = svm.SVMParams(C=10.0, gamma=1.0, l=jnp.inf, tol=1e-6)
    s = svm.init(4, 1)
    for xs, ys in [([-1.0, 1.0], [-1, 1]), ([3.0], [1]), ([-4.0], [-1])]:
        s = _round4(s, xs, ys, p)
    # Full: SVs -1, 1; non-SVs 3 (r = 2: Step 1 in round 2, counted in round 3) and -4 (r = 0).
    np.testing.assert_array_equal(np.asarray(s.r)[np.argsort(np.asarray(s.X[:, 0]))], [0, 0, 0, 2])
    s1 = _round4(s, [5.0], [1], p)
    assert sorted(np.asarray(s1.X[:, 0]).tolist()) == [-4, -1, 1, 5]  # 3 gave way (larger r)
    s2 = _round4(s1, [6.0, 7.0], [1, 1], p)
    assert sorted(np.asarray(s2.X[:, 0]).tolist()) == [-1, 1, 6, 7]
    # Only SVs left: the oldest SVs give way; y^T alpha = 0 restored, G recomputed, no NaN.
    a3 = _add(s2, np.array([[0.2], [0.4], [0.6], [-0.3]], np.float32),
              np.array([1.0, 1.0, 1.0, -1.0], np.float32), p, kernel="linear")
    np.testing.assert_allclose(float(jnp.sum(a3.alpha * a3.y)), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(a3.grad), _grad_np(a3, p, "linear"), atol=1e-4)
    s3 = _round4(s2, [0.2, 0.4, 0.6, -0.3], [1, 1, 1, -1], p, n_iter=200)
    assert np.all(np.isfinite(np.asarray(s3.alpha)))
    np.testing.assert_allclose(float(jnp.sum(s3.alpha * s3.y)), 0.0, atol=1e-5)
    assert np.all(np.asarray(s3.alpha) <= 10.0) and np.all(np.asarray(s3.alpha) >= 0.0)


def test_incremental_gradient_matches_recomputed():
    """add_samples and SMO update G incrementally; along a stream with evictions it stays G = Q a - 1."""
    X, y = _data(120, 4, seed=5)
    p = svm.SVMParams(C=2.0, gamma=0.4, l=3.0, tol=1e-3)
    s = svm.init(24, 4)  # small budget: SVs give way
    for i in range(0, 120, 6):
        s = _rnd(s, X[i:i + 6], y[i:i + 6], p, kernel="rbf", n_iter=40)
        np.testing.assert_allclose(np.asarray(s.grad), _grad_np(s, p, "rbf"), atol=1e-4)
        np.testing.assert_allclose(float(jnp.sum(s.alpha * s.y)), 0.0, atol=1e-4)


def _stream_one(p, X, y, kernel):
    s = svm.stream(svm.init(64, X.shape[1]), X, y, p, kernel=kernel, n_iter=10, round_size=4)
    return svm.decision_function(s, p, X, kernel=kernel), s


@pytest.mark.parametrize("kernel,gamma", KERNELS[1:])  # the tracker's kernel (compile time)
def test_plain_jit_vmap_agree(kernel, gamma):
    X, y = _data(48, 4, seed=1)
    Cs = jnp.array([0.5, 2.0, 8.0], jnp.float32)
    gs = jnp.array([gamma, 2 * gamma, 0.5 * gamma], jnp.float32)
    ps = svm.SVMParams(C=Cs, gamma=gs, l=jnp.array([4.0, 2.0, jnp.inf]), tol=jnp.full(3, 1e-3))
    jitted = jax.jit(_stream_one, static_argnames=("kernel",))
    loop = [np.asarray(jitted(jax.tree.map(lambda a, i=i: a[i], ps), X, y, kernel)[0]) for i in range(3)]
    plain = np.asarray(_stream_one(jax.tree.map(lambda a: a[0], ps), X, y, kernel)[0])
    np.testing.assert_allclose(plain, loop[0], rtol=1e-4, atol=1e-4)
    vm = jax.jit(jax.vmap(_stream_one, in_axes=(0, None, None, None)), static_argnames=("kernel",))
    fv, sv = vm(ps, X, y, kernel)
    for i in range(3):
        np.testing.assert_allclose(np.asarray(fv[i]), loop[i], rtol=1e-4, atol=1e-4)
    assert sv.alpha.shape == (3, 64)


def test_no_recompilation_and_state_structure():
    X, y = _data(32, 3, seed=2)
    traces = []

    def counted(*args, **kwargs):
        traces.append(1)  # runs once per trace/compile
        return svm.round(*args, **kwargs)

    rnd = jax.jit(counted, static_argnames=("kernel", "n_iter"))
    p = svm.SVMParams(C=jnp.float32(1.0), gamma=jnp.float32(0.5), l=jnp.float32(4.0), tol=jnp.float32(1e-3))
    s0 = svm.init(16, 3)
    s = rnd(s0, X[:4], y[:4], p, kernel="rbf", n_iter=5)
    s = rnd(s, X[4:8], y[4:8], p._replace(C=jnp.float32(3.0)), kernel="rbf", n_iter=5)
    s = rnd(s, X[8:12], y[8:12], p, kernel="rbf", n_iter=5)
    assert len(traces) == 1
    assert rnd._cache_size() == 1
    assert jax.tree.structure(s) == jax.tree.structure(s0)
    for a, b in zip(s, s0):
        assert a.shape == b.shape and a.dtype == b.dtype


def test_tracker_call_pattern():
    """The tracker's calls (add, fixed-count fit_steps, prune(state, params)) under vmap."""
    X, y = _data(36, 3, seed=4)
    p = svm.SVMParams(C=jnp.float32(1.0), gamma=jnp.float32(0.5), l=jnp.float32(4.0), tol=jnp.float32(1e-3))

    def frame(s, Xb, yb, m):
        s = svm.add_samples(s, Xb, yb, p, kernel="rbf", mask=m)
        s = svm.fit_steps(s, p, kernel="rbf", n_iter=20)
        return svm.prune(s, p)

    s0 = jax.tree.map(lambda a: jnp.broadcast_to(a, (2,) + a.shape), svm.init(16, 3))
    m = jnp.array([[True] * 12, [True] * 6 + [False] * 6])
    s = jax.jit(jax.vmap(frame, in_axes=(0, None, None, 0)))(s0, X[:12], y[:12], m)
    assert s.active.sum(axis=1).tolist() == [12, 6]
    assert np.all(np.isfinite(np.asarray(s.rho)))


def test_degenerate_inputs_no_nan():
    p = svm.SVMParams(C=1.0, gamma=0.5, l=4.0, tol=1e-3)
    Xq = jnp.ones((5, 2))
    for kernel in ("rbf", "linear"):
        s = svm.init(8, 2)
        assert np.all(np.isfinite(np.asarray(_dec(s, p, Xq, kernel=kernel))))
        s = _fit(s, p, kernel=kernel, n_iter=5)  # empty buffer
        assert np.all(np.isfinite(np.asarray(s.alpha))) and np.isfinite(float(s.rho))
        # all one class: predicts that class, and nothing is counted (Step 1 not done)
        s1 = s
        for _ in range(3):
            s1 = _rnd(s1, jnp.zeros((4, 2)), jnp.ones(4), p, kernel=kernel, n_iter=5)
        f1 = np.asarray(_dec(s1, p, Xq, kernel=kernel))
        assert np.all(np.isfinite(f1)) and np.all(f1 > 0)
        assert int(s1.active.sum()) == 8 and not bool(s1.started)
        # identical samples with opposite labels
        s2 = _rnd(s, jnp.ones((4, 2)), jnp.array([1.0, -1.0, 1.0, -1.0]), p, kernel=kernel, n_iter=5)
        assert np.all(np.isfinite(np.asarray(s2.alpha))) and np.isfinite(float(s2.rho))
        assert np.all(np.isfinite(np.asarray(_dec(s2, p, Xq, kernel=kernel))))
        # masked-out rows are not added
        s3 = _add(s, jnp.ones((4, 2)), jnp.ones(4), p, kernel=kernel,
                  mask=jnp.array([False, True, False, False]))
        assert int(s3.active.sum()) == 1
    with pytest.raises(ValueError):
        svm.stream(svm.init(8, 2), jnp.ones((5, 2)), jnp.ones(5), p, kernel="rbf", n_iter=5, round_size=2)
    with pytest.raises(ValueError):
        svm.kernel_matrix(p, Xq, Xq, kernel="poly")


@pytest.mark.parametrize("kernel,gamma", KERNELS)
def test_feature_distance(kernel, gamma):
    p = svm.SVMParams(gamma=gamma)
    x1 = jnp.array([0.3, -1.0, 2.0])
    x2 = jnp.array([1.0, 0.5, -0.5])
    k = lambda a, b: float(svm.kernel_matrix(p, a[None], b[None], kernel=kernel)[0, 0])  # noqa: E731
    ref = np.sqrt(k(x1, x1) - 2 * k(x1, x2) + k(x2, x2))
    np.testing.assert_allclose(float(svm.feature_distance(p, x1, x2, kernel=kernel)), ref, rtol=1e-5)
    if kernel == "linear":
        np.testing.assert_allclose(ref, np.linalg.norm(np.asarray(x1 - x2)), rtol=1e-5)
    assert float(svm.feature_distance(p, x1, x1, kernel=kernel)) == 0.0
    g = jax.grad(lambda a: svm.feature_distance(p, a, x1, kernel=kernel))(x1)
    assert np.all(np.isfinite(np.asarray(g)))
