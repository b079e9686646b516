"""ASVM core: a budgeted incremental/decremental kernel SVM (paper §2, Algorithm 2).

A fixed-capacity buffer of ``B`` training samples with their dual variables,
trained by warm-started SMO pair updates, with Algorithm 2's bookkeeping.
Every function is pure, jits and vmaps (over class pairs, over
hyperparameters, over tracker configurations); all shapes are static.

Public interface (``tracker`` / ``kernel`` use the first six)::

    SVMParams(C, gamma, l, tol)                              # float leaves: vmappable
    init(capacity, dim, dtype=jnp.float32) -> SVMState
    add_samples(state, X, y, params, *, kernel, mask=None) -> SVMState   # Step 2
    fit_steps(state, params, *, kernel, n_iter, early_exit=False) -> SVMState  # retrain
    prune(state, params, *, added=True) -> SVMState                     # Steps 1, 3
    decision_function(state, params, X, *, kernel) -> (m,)
    round(state, X, y, params, *, kernel, n_iter, mask=None, early_exit=False)
    stream(state, X, y, params, *, kernel, n_iter, round_size=1, mask=None,
           early_exit=False)                                            # Step 4
    kernel_matrix, feature_distance (§3 (3)), support_mask, kkt_gap, dual_objective

``kernel`` is a static string: ``"rbf"`` (K(x, y) = exp(-gamma ||x - y||^2),
the paper's p in Table 2) or ``"linear"`` (K = x . y, Table 1).

Solver. libsvm's C-SVC dual with the bias, ``min_a 1/2 a^T Q a - e^T a``
s.t. ``0 <= a_i <= C``, ``y^T a = 0``, ``Q_ij = y_i y_j K_ij``, solved by SMO
pair updates with libsvm's second-order working-set selection (Fan, Chen &
Lin 2005). ``fit_steps`` runs ``n_iter`` updates in a ``lax.fori_loop``; an
update whose maximal KKT violation is below ``tol`` is a no-op, so the count
is a fixed cost under vmap (the tracker's mode). ``early_exit=True`` runs
until the violation is below ``tol`` (``n_iter`` caps it): the paper's
"retrain" (Step 2) to convergence, used by ``ASVMClassifier`` and Tables
1-2. Under ``vmap`` (one-vs-one pairs, grids) that solver has its own
batching rule (``jax.custom_batching.custom_vmap``): members run in
lockstep only while many are unconverged, the slow ones finish in ever
smaller batches, and each member gets exactly the updates it would get
alone. The bias is recovered from the KKT conditions as libsvm's
``calculate_rho``: the mean of ``y_i G_i`` over free SVs, or, when every SV
is at a bound, the midpoint of ``[max L, min U]`` with U = {a = 0, y = +1} u
{a = C, y = -1} and L = {a = 0, y = -1} u {a = C, y = +1};
``f(x) = sum_i a_i y_i K(x_i, x) - rho``. The B x B Gram matrix is cached
and the gradient ``G = Q a - 1`` is updated incrementally, so an SMO update
costs O(B) and adding k samples O(k B d) (O(B^2) more only when a support
vector has to give way, see below). CPU notes, measured: argmax is two plain
reductions and updates are ``where`` on an index mask (XLA:CPU's variadic
argmax and scatters are several times slower under vmap), and nothing reads
the Gram matrix or X before they are updated in place (XLA would copy them).

Buffer. ``add_samples`` writes the k new samples (a = 0, r = 0, Step 2)
into the k slots chosen by ``lax.top_k`` on the priority
(inactive slot) > (non-SV, larger r first, then older) > (SV, older first).
If a support vector has to give way (buffer full of SVs), its mass is
dropped and ``y^T a = 0`` is restored by shrinking the alphas of the class
with the excess proportionally (inside the box); the next retraining
re-optimises.

Algorithm 2, as read here.

* Step 1: counting starts only once the retrained training set T holds both
  support vectors and non-support vectors (``state.started``). Until then
  no r is counted and nothing leaves, so a stream that opens with one class
  (no SV can exist) keeps its first samples. In the round where T first
  holds both, every sample of T gets ``r = l(x)`` (eq. 1: 1 for a non-SV, 0
  for an SV), as the paper's Step 1 says.
* Step 3: after each later retraining, every sample that was in T before
  this round's additions (``j = 1..m``; this round's samples are ``fresh``
  and not counted) and is not a support vector (``a_j <= 1e-6 C``) gets
  ``r_j += 1``; the r of a support vector "remains" (is not reset). Samples
  with ``r >= l`` leave T; they have a = 0, so the decrement leaves the
  optimum unchanged. (Only non-SVs reach ``r >= l``, so this is the
  paper's 3.2.2 exactly.)
* A round is: add the round's samples (Step 2), retrain, Step 3. An
  *empty round* is one whose mask adds nothing (the one-vs-one estimator
  gives a class pair no sample in most rounds; streams are padded to
  static lengths). An empty round is not a round of Algorithm 2: ``round``
  and ``stream`` return the state unchanged, bit for bit, so a stream cut
  into pieces, each padded, gives what the whole stream gives. ``prune``
  takes ``added=False`` for callers that run the steps themselves.
* Round size. The paper retrains after every addition (one sample per
  round). ``stream``'s ``round_size`` adds that many samples per retraining
  (see ``jaxsal.svm.estimator`` for why rounds of more than one sample are
  the better reading of Algorithm 2 on a stream that has to converge); the
  tracker's round is one frame's samples.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.typing import ArrayLike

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
]

_KERNELS = ("rbf", "linear")
_TAU = 1e-12  # libsvm's floor on the pair curvature (identical samples)
_SV_REL = 1e-6  # alpha <= _SV_REL * C counts as a non-support vector
_SHRINK = 4  # batched SMO: each level of stragglers is a quarter of the one before


class SVMParams(NamedTuple):
    """Float hyperparameters (pytree leaves, so they vmap).

    Attributes:
        C: box constraint, > 0.
        gamma: RBF width of K = exp(-gamma ||x - y||^2) (the paper's p; ignored
            by "linear").
        l: Algorithm 2's threshold; a sample leaves when r >= l (float so it
            vmaps; ``jnp.inf`` gives a plain incremental SVM).
        tol: stopping tolerance on the maximal KKT violation (libsvm's eps).
    """

    C: ArrayLike = 1.0
    gamma: ArrayLike = 1.0
    l: ArrayLike = 4.0
    tol: ArrayLike = 1e-3


class SVMState(NamedTuple):
    """Buffer of capacity B, feature dimension d.

    Attributes:
        X: (B, d) samples. y: (B,) labels +-1 (1 in inactive slots).
        alpha: (B,) dual variables, 0 in inactive slots.
        grad: (B,) G = Q alpha - 1 over active samples (0 elsewhere).
        gram: (B, B) kernel cache K(X_i, X_j) (stale rows for inactive slots).
        rho: () bias term, f(x) = sum a y K - rho.
        r: (B,) int32 Algorithm 2 counters. active: (B,) bool.
        fresh: (B,) bool, added in the current round (not counted by Step 3).
        stamp: (B,) int32 round of insertion. t: () int32 count of rounds
            that added samples.
        started: () bool, Step 1 is done (T has held SVs and non-SVs), so
            Step 3 counts.
    """

    X: jax.Array
    y: jax.Array
    alpha: jax.Array
    grad: jax.Array
    gram: jax.Array
    rho: jax.Array
    r: jax.Array
    active: jax.Array
    fresh: jax.Array
    stamp: jax.Array
    t: jax.Array
    started: jax.Array


def init(capacity: int, dim: int, dtype=jnp.float32) -> SVMState:
    """Empty buffer.

    Args:
        capacity: B, static. dim: d, static. dtype: float dtype of the state.

    Returns:
        An SVMState with no active sample (decision function 0 everywhere).

    Example:
        >>> s = init(64, 3)
        >>> s.X.shape, bool(s.started)
        ((64, 3), False)
    """
    if capacity < 1 or dim < 1:
        raise ValueError(f"capacity and dim must be >= 1, got {capacity}, {dim}")
    # Separate buffers per field, so that callers may donate the state.
    z = lambda dt: jnp.zeros((capacity,), dt)  # noqa: E731
    return SVMState(
        X=jnp.zeros((capacity, dim), dtype), y=jnp.ones((capacity,), dtype),
        alpha=z(dtype), grad=z(dtype), gram=jnp.zeros((capacity, capacity), dtype),
        rho=jnp.zeros((), dtype), r=z(jnp.int32), active=z(bool), fresh=z(bool),
        stamp=z(jnp.int32), t=jnp.zeros((), jnp.int32), started=jnp.zeros((), bool))


def kernel_matrix(params: SVMParams, X1: ArrayLike, X2: ArrayLike, *, kernel: str) -> jax.Array:
    """K(X1_i, X2_j): X1 (n1, d), X2 (n2, d) -> (n1, n2). RBF: exp(-gamma ||x - y||^2)."""
    if kernel not in _KERNELS:
        raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}")
    X1 = jnp.asarray(X1)
    X2 = jnp.asarray(X2)
    dot = X1 @ X2.T
    if kernel == "linear":
        return dot
    sq = jnp.sum(X1 * X1, axis=1)[:, None] + jnp.sum(X2 * X2, axis=1)[None, :] - 2.0 * dot
    return jnp.exp(-jnp.asarray(params.gamma, dot.dtype) * jnp.maximum(sq, 0.0))


def feature_distance(params: SVMParams, x1: ArrayLike, x2: ArrayLike, *, kernel: str) -> jax.Array:
    """Feature-space distance of §3 (3): sqrt(K11 - 2 K12 + K22), x1, x2: (d,) -> ().

    Safe at x1 == x2 (0, finite gradient).
    """
    k = kernel_matrix(params, jnp.stack([x1, x2]), jnp.stack([x1, x2]), kernel=kernel)
    v = k[0, 0] - 2.0 * k[0, 1] + k[1, 1]
    pos = v > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, v, 1.0)), 0.0)


def support_mask(state: SVMState, params: SVMParams) -> jax.Array:
    """(B,) bool: active samples with alpha > 1e-6 C (eq. 1's l(x) = 0)."""
    return state.active & (state.alpha > _SV_REL * jnp.asarray(params.C, state.alpha.dtype))


def _select(pred, new: SVMState, old: SVMState) -> SVMState:
    """``new`` where ``pred`` else ``old``, field by field, O(B).

    ``gram`` and ``X`` are taken from ``new``: callers use this only where
    they are equal (an add that adds nothing leaves both untouched).
    """
    keep = {"gram", "X"}
    return SVMState(*(n if f in keep else jnp.where(pred, n, o)
                      for f, n, o in zip(SVMState._fields, new, old)))


def _grad(alpha, y, gram, active):
    """G = Q alpha - 1 on the active samples, 0 elsewhere, (B,). O(B^2)."""
    return jnp.where(active, y * (gram @ (alpha * y)) - 1.0, 0.0)


def _if_any(pred, fn, carry):
    """``fn(carry)`` if ``pred`` else ``carry``, by a one-trip ``while_loop``.

    Not ``cond``: under vmap a batched ``cond`` runs ``fn`` for every member;
    this runs it only when some member needs it. ``fn(on, carry)`` gets the
    trip's flag ``on`` (True) and must scale its work by it: XLA hoists
    loop-invariant work out of the loop, where it would run always.
    """
    return lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros_like(c[0]), fn(c[0], c[1])), (pred, carry))[1]


def add_samples(state: SVMState, X: ArrayLike, y: ArrayLike, params: SVMParams, *,
                kernel: str, mask: ArrayLike | None = None) -> SVMState:
    """Algorithm 2 Step 2: T <- T u {(x, y)} with alpha = 0 and r = 0.

    Args:
        state: current buffer (capacity B).
        X: (k, d) new samples, k <= B (static). y: (k,) labels, > 0 means +1.
        params: hyperparameters (gamma for the Gram rows, C for the SV test).
        kernel: "rbf" | "linear" (static).
        mask: optional (k,) bool; False rows are not added (the one-vs-one
            vmap skips samples of other classes this way). With no row added
            the state is returned unchanged.

    Returns:
        The buffer with the new samples in the slots chosen by priority
        (inactive > non-SV with larger r, then older > SV, older first) and
        the gradient updated. Not yet retrained.
    """
    X = jnp.asarray(X, state.X.dtype)
    k = X.shape[0]
    B = state.X.shape[0]
    if k > B:
        raise ValueError(f"cannot add {k} samples to a buffer of capacity {B}")
    ys = jnp.where(jnp.asarray(y) > 0, 1.0, -1.0).astype(state.y.dtype)
    m = jnp.ones((k,), bool) if mask is None else jnp.asarray(mask, bool)
    sv = support_mask(state, params)
    # Priority as a float32 key (exact below 2^24: XLA:CPU's integer top_k is very slow).
    cls = jnp.where(~state.active, 2, jnp.where(sv, 0, 1))
    age = jnp.clip(state.t - state.stamp, 0, 2**14 - 1)
    prio = cls * 2**22 + jnp.where(cls == 1, jnp.clip(state.r, 0, 255), 0) * 2**14 + age
    prio = prio.astype(jnp.float32)
    slots = _argmax(prio)[0][None] if k == 1 else lax.top_k(prio, k)[1]
    rank = jnp.clip(jnp.cumsum(m) - 1, 0, k - 1)
    idx = jnp.where(m, slots[rank], B)  # B = out of range: dropped
    ev = jnp.zeros((B,), bool).at[idx].set(True, mode="drop")
    active = state.active | ev
    alpha0 = jnp.where(ev, 0.0, state.alpha)
    Xn = state.X.at[idx].set(X, mode="drop")
    yn = state.y.at[idx].set(ys, mode="drop")
    # A slot that held alpha mass gave way: restore y^T alpha = 0 by shrinking the class
    # with the excess. The old Gram matrix and X are not read (that would cost XLA a copy
    # of them per call); the gradient is recomputed from the new Gram matrix instead.
    lost = jnp.any(ev & (state.alpha != 0))
    s = jnp.sum(yn * alpha0)
    pos = jnp.sum(jnp.where(yn > 0, alpha0, 0.0))
    neg = jnp.sum(jnp.where(yn < 0, alpha0, 0.0))
    fpos = jnp.where(s > 0, 1.0 - s / jnp.where(pos > 0, pos, 1.0), 1.0)
    fneg = jnp.where(s < 0, 1.0 + s / jnp.where(neg > 0, neg, 1.0), 1.0)
    alpha = jnp.where(lost, alpha0 * jnp.clip(jnp.where(yn > 0, fpos, fneg), 0.0, 1.0), alpha0)
    krows = kernel_matrix(params, X, Xn, kernel=kernel).astype(state.gram.dtype)  # (k, B)
    gram = state.gram.at[idx, :].set(krows, mode="drop")
    gram = gram.at[:, idx].set(krows.T, mode="drop")
    # Old rows keep G (their alpha and kernel columns are unchanged unless mass was lost);
    # new rows: G = y K(x, X) (alpha y) - 1, O(k B).
    g_new = ys * (krows @ (alpha * yn)) - 1.0
    grad = jnp.where(active, state.grad.at[idx].set(g_new, mode="drop"), 0.0)
    grad = _if_any(lost, lambda on, c: (_grad(c[1] * on, yn, gram, active), c[1]), (grad, alpha))[0]
    zero_i = jnp.zeros((k,), jnp.int32)
    return state._replace(
        X=Xn, y=yn, alpha=alpha, gram=gram, active=active, grad=grad,
        r=state.r.at[idx].set(zero_i, mode="drop"),
        fresh=state.fresh.at[idx].set(True, mode="drop"),
        stamp=state.stamp.at[idx].set(zero_i + state.t, mode="drop"),
        t=state.t + jnp.any(m).astype(jnp.int32))


def _bounds(y, alpha, active, C):
    up = active & (((y > 0) & (alpha < C)) | ((y < 0) & (alpha > 0)))
    low = active & (((y > 0) & (alpha > 0)) | ((y < 0) & (alpha < C)))
    return up, low


def _argmax(x):
    """(index of the first maximum, maximum) of a vector. Two plain reductions: XLA:CPU's
    variadic (value, index) reduction behind ``jnp.argmax`` is several times slower."""
    m = jnp.max(x)
    return jnp.min(jnp.where(x == m, jnp.arange(x.shape[0]), x.shape[0])), m


def _smo_step(alpha, grad, y, gram, active, diag, C, tol, run, member=None):
    """One pair update (WSS2) of ``(alpha, grad)`` on the buffer ``(y, gram, active)``.

    ``member``: None, or an index into a leading axis of ``gram`` (the batched
    solver reads the rows of a member's Gram matrix in place, without a copy).

    Only alpha and grad are carried through the loops: under vmap a
    ``while_loop`` selects its whole carry on every trip, and the B x B Gram
    matrix must not be part of it. Updates are ``where`` on an index mask,
    not scatters (cheaper on CPU, and under vmap).

    Returns:
        ``(alpha, grad, gap)``, gap the KKT violation m - M measured before the update.
    """
    big = jnp.finfo(alpha.dtype).max / 4
    up, low = _bounds(y, alpha, active, C)
    score = -y * grad
    i, m = _argmax(jnp.where(up, score, -big))
    Mlow = jnp.min(jnp.where(low, score, big))
    row = (lambda r: gram[r]) if member is None else (lambda r: gram[member, r])
    ki = row(i)
    b = m - score
    a = jnp.maximum(diag[i] + diag - 2.0 * ki, _TAU)
    cand = low & (b > 0)
    j, best = _argmax(jnp.where(cand, (b * b) / a, -big))
    go = run & (m > -big) & (best > -big) & (m - Mlow > tol)
    yi, yj = y[i], y[j]
    ai, aj = alpha[i], alpha[j]
    ub_i = jnp.where(yi > 0, C - ai, ai)
    ub_j = jnp.where(yj > 0, aj, C - aj)
    lam_free = b[j] / a[j]
    lam = jnp.where(go, jnp.clip(jnp.minimum(lam_free, jnp.minimum(ub_i, ub_j)), 0.0, None), 0.0)
    new_i = jnp.where(go & (lam >= ub_i), jnp.where(yi > 0, C, 0.0), ai + yi * lam)
    new_j = jnp.where(go & (lam >= ub_j), jnp.where(yj > 0, 0.0, C), aj - yj * lam)
    slot = jnp.arange(alpha.shape[0])
    alpha = jnp.where(slot == i, new_i, jnp.where(slot == j, new_j, alpha))
    # Q[:, i] da_i + Q[:, j] da_j with da_i = y_i lam, da_j = -y_j lam.
    grad = grad + jnp.where(active, lam * y * (ki - row(j)), 0.0)
    return alpha, grad, m - Mlow


def _rho(state: SVMState, C) -> jax.Array:
    """libsvm's calculate_rho: mean y G over free SVs, else the midpoint of [max L, min U]."""
    big = jnp.finfo(state.alpha.dtype).max / 4
    yg = state.y * state.grad
    free = state.active & (state.alpha > 0) & (state.alpha < C)
    nfree = jnp.sum(free)
    mean_free = jnp.sum(jnp.where(free, yg, 0.0)) / jnp.maximum(nfree, 1)
    pos, neg = state.y > 0, state.y < 0
    at0, atC = state.alpha <= 0, state.alpha >= C
    # y f(x) >= 1 at a = 0 and <= 1 at a = C give rho <= y G on U and rho >= y G on L.
    upper = state.active & ((at0 & pos) | (atC & neg))
    lower = state.active & ((at0 & neg) | (atC & pos))
    ub = jnp.min(jnp.where(upper, yg, big))
    lb = jnp.max(jnp.where(lower, yg, -big))
    has_ub, has_lb = jnp.any(upper), jnp.any(lower)
    mid = jnp.where(has_ub & has_lb, 0.5 * (ub + lb), jnp.where(has_ub, ub, jnp.where(has_lb, lb, 0.0)))
    return jnp.where(nfree > 0, mean_free, mid).astype(state.rho.dtype)


def kkt_gap(state: SVMState, params: SVMParams) -> jax.Array:
    """Maximal KKT violation m(alpha) - M(alpha), () (libsvm's stopping test: converged
    when <= tol; very negative when no pair can move, e.g. one class only)."""
    C = jnp.asarray(params.C, state.alpha.dtype)
    big = jnp.finfo(state.alpha.dtype).max / 4
    up, low = _bounds(state.y, state.alpha, state.active, C)
    score = -state.y * state.grad
    return jnp.max(jnp.where(up, score, -big)) - jnp.min(jnp.where(low, score, big))


@functools.cache
def _converge(n_iter: int):
    """SMO to ``tol`` (at most ``n_iter`` updates) on ``(alpha, grad)``; a ``custom_vmap``.

    Unbatched: a ``while_loop`` that stops when the violation is below tol.
    Batched (the one-vs-one pairs, a grid), a plain vmap would run every member
    in lockstep until the slowest has converged (one-vs-one pairs differ by
    10-30x in the updates they need). The batching rule instead runs the P
    members in lockstep only while more than ``ceil(P / 4)`` of them are
    unconverged, then gathers those into a batch of their own, and so on down
    to one member: the work follows the members' own update counts, not P
    times the largest (each level is one more copy of the update in the
    compiled program: a quarter per level trades compile time against it).
    Each member gets exactly the updates it would get alone.
    """
    def alone(alpha, grad, y, gram, active, C, tol, run):
        diag = jnp.diagonal(gram)

        def cond(c):
            return (c[0] < n_iter) & (c[3] > tol) & run  # c[3]: violation seen by the last step

        def body(c):
            return (c[0] + 1, *_smo_step(c[1], c[2], y, gram, active, diag, C, tol, run))

        init_gap = jnp.asarray(jnp.inf, alpha.dtype)
        _, alpha, grad, _ = lax.while_loop(cond, body, (0, alpha, grad, init_gap))
        return alpha, grad

    solve = jax.custom_batching.custom_vmap(alone)

    @solve.def_vmap
    def _batched(P, in_batched, alpha, grad, y, gram, active, C, tol, run):
        args = [a if b else jnp.broadcast_to(a, (P,) + jnp.shape(a))
                for a, b in zip((alpha, grad, y, gram, active, C, tol, run), in_batched)]
        alpha, grad, y, gram, active, C, tol, run = args
        diag = jnp.diagonal(gram, axis1=1, axis2=2)
        step = jax.vmap(_smo_step, in_axes=(0, 0, 0, None, 0, 0, 0, 0, 0, 0))
        sizes = [P]
        while sizes[-1] > 1:
            sizes.append(-(-sizes[-1] // _SHRINK))

        def level(n, c, member, y, active, diag, C, tol, run):
            """Lockstep while more than sizes[n + 1] members are unconverged, then recurse on them."""
            more = sizes[n + 1] if n + 1 < len(sizes) else 0

            def todo(c):
                return run & (c[0] < n_iter) & (c[3] > tol)

            def body(c):
                on = todo(c)
                a, g, gap = step(c[1], c[2], y, gram, active, diag, C, tol, on, member)
                return c[0] + on, a, g, jnp.where(on, gap, c[3])

            c = lax.while_loop(lambda c: jnp.sum(todo(c)) > more, body, c)
            if more == 0:
                return c
            sel = lax.top_k(todo(c).astype(jnp.float32), more)[1]  # all unconverged members, and others
            sub = lambda a: a[sel]  # noqa: E731
            cs = level(n + 1, tuple(map(sub, c)), *map(sub, (member, y, active, diag, C, tol, run)))
            return tuple(a.at[sel].set(b) for a, b in zip(c, cs))

        c = (jnp.zeros((P,), jnp.int32), alpha, grad, jnp.full((P,), jnp.inf, alpha.dtype))
        c = level(0, c, jnp.arange(P), y, active, diag, C, tol, run)
        return (c[1], c[2]), (True, True)

    return solve


def _solve(state: SVMState, C, tol, n_iter: int, early_exit: bool, run) -> SVMState:
    if early_exit:
        alpha, grad = _converge(n_iter)(state.alpha, state.grad, state.y, state.gram, state.active, C, tol,
                                        jnp.asarray(run, bool))
    else:
        diag = jnp.diagonal(state.gram)

        def fbody(_, c):
            return _smo_step(c[0], c[1], state.y, state.gram, state.active, diag, C, tol, run)[:2]

        alpha, grad = lax.fori_loop(0, n_iter, fbody, (state.alpha, state.grad))
    state = state._replace(alpha=alpha, grad=grad)
    return state._replace(rho=_rho(state, C))


def fit_steps(state: SVMState, params: SVMParams, *, kernel: str, n_iter: int,
              early_exit: bool = False) -> SVMState:
    """Algorithm 2's retraining: up to ``n_iter`` warm-started SMO pair updates.

    Second-order working-set selection (libsvm WSS2); an update with a
    maximal KKT violation below ``params.tol`` does nothing, so ``n_iter``
    is a fixed cost under vmap. The bias ``rho`` is recomputed from the KKT
    conditions afterwards (libsvm); the pair updates keep y^T alpha = 0.

    Args:
        state: buffer. params: C and tol are used. kernel: unused (the Gram
            cache holds it), static, kept for a uniform interface.
        n_iter: static number of pair updates (the maximum if ``early_exit``).
        early_exit: static; stop as soon as the KKT violation is below tol
            (``lax.while_loop``; under vmap it runs until the slowest member
            converges). False (default): fixed-cost ``lax.fori_loop``.

    Returns:
        The buffer with updated alpha, grad and rho.

    Example:
        >>> p = SVMParams(C=10.0, l=jnp.inf, tol=1e-4)
        >>> s = add_samples(init(8, 1), jnp.array([[-1.0], [1.0]]), jnp.array([-1, 1]), p, kernel="linear")
        >>> s = fit_steps(s, p, kernel="linear", n_iter=10)
        >>> [f"{v:.3f}" for v in decision_function(s, p, jnp.array([[-1.0], [0.0], [2.0]]), kernel="linear")]
        ['-1.000', '0.000', '2.000']
    """
    del kernel
    C = jnp.asarray(params.C, state.alpha.dtype)
    tol = jnp.asarray(params.tol, state.alpha.dtype)
    return _solve(state, C, tol, n_iter, early_exit, jnp.bool_(True))


def prune(state: SVMState, params: SVMParams, *, added: ArrayLike = True) -> SVMState:
    """Algorithm 2 Steps 1 and 3 after a retraining; clears the ``fresh`` marks.

    Before Step 1 is done (``state.started`` False) nothing is counted; the
    first time T holds both SVs and non-SVs, every sample gets r = l(x)
    (1 for a non-SV, 0 for an SV). After that, non-SVs that are not fresh
    get r += 1 and those with r >= l leave (they have alpha = 0, so the
    solution is kept; their slots become inactive).

    Args:
        state: a retrained buffer. params: C (SV test) and l.
        added: keyword-only () bool; False: the round added nothing, it is
            no round of Algorithm 2 and the state is returned unchanged.

    Returns:
        The buffer after the bookkeeping.
    """
    dt = state.alpha.dtype
    sv = support_mask(state, params)
    nonsv = state.active & ~sv
    begin = ~state.started & jnp.any(sv) & jnp.any(nonsv)
    counted = (nonsv & ~state.fresh).astype(jnp.int32)
    r = jnp.where(state.started, state.r + counted, jnp.where(begin, nonsv.astype(jnp.int32), state.r))
    drop = state.started & nonsv & (r.astype(dt) >= jnp.asarray(params.l, dt))
    active = state.active & ~drop
    new = state._replace(
        r=jnp.where(drop, 0, r), active=active, fresh=jnp.zeros_like(state.fresh),
        alpha=jnp.where(active, state.alpha, 0.0), grad=jnp.where(active, state.grad, 0.0),
        started=state.started | begin)
    if added is True:
        return new
    return _select(jnp.asarray(added, bool), new, state)


def round(state: SVMState, X: ArrayLike, y: ArrayLike, params: SVMParams, *, kernel: str,  # noqa: A001
          n_iter: int, mask: ArrayLike | None = None, early_exit: bool = False) -> SVMState:
    """One round of Algorithm 2: add (Step 2), retrain, Steps 1/3 bookkeeping.

    Args:
        state: buffer. X: (k, d) this round's samples; y: (k,); mask:
            optional (k,) bool of the rows to add. params, kernel, n_iter,
            early_exit: as :func:`add_samples` and :func:`fit_steps`.

    Returns:
        The buffer after the round; exactly ``state`` if no row is added
        (an empty round is not a round: no retraining, no counting).
    """
    m = jnp.ones((X.shape[0],), bool) if mask is None else jnp.asarray(mask, bool)
    go = jnp.any(m)
    C = jnp.asarray(params.C, state.alpha.dtype)
    tol = jnp.asarray(params.tol, state.alpha.dtype)
    s = add_samples(state, X, y, params, kernel=kernel, mask=m)
    s = _solve(s, C, tol, n_iter, early_exit, go)
    s = prune(s, params)
    return _select(go, s, state)


def stream(state: SVMState, X: ArrayLike, y: ArrayLike, params: SVMParams, *, kernel: str,
           n_iter: int, round_size: int = 1, mask: ArrayLike | None = None,
           early_exit: bool = False) -> SVMState:
    """Rounds over a stream (Step 4), ``round_size`` samples per round, by ``lax.scan``.

    Args:
        state: buffer. X: (n, d) with n divisible by ``round_size`` (static);
            y: (n,); mask: optional (n,) bool (masked rows are skipped; a
            round with no row left is skipped entirely).
        params, kernel, n_iter, early_exit: as :func:`round`.

    Returns:
        The buffer after the stream.

    Example:
        >>> X = jnp.array([[-2.0], [2.0], [-1.0], [1.0], [-3.0], [3.0]])
        >>> y = jnp.array([-1, 1, -1, 1, -1, 1])
        >>> p = SVMParams(C=10.0, l=2.0)
        >>> s = stream(init(8, 1), X, y, p, kernel="linear", n_iter=50, round_size=2)
        >>> sorted(float(v) for v in s.X[s.active, 0])  # -2 and 2 left: non-SVs for l = 2 rounds
        [-3.0, -1.0, 1.0, 3.0]
    """
    X = jnp.asarray(X, state.X.dtype)
    n = X.shape[0]
    if round_size < 1 or n % round_size:
        raise ValueError(f"stream length {n} not divisible by round_size {round_size}")
    m = jnp.ones((n,), bool) if mask is None else jnp.asarray(mask, bool)
    R = n // round_size
    xs = (X.reshape(R, round_size, X.shape[1]), jnp.asarray(y).reshape(R, round_size), m.reshape(R, round_size))

    def body(s, chunk):
        xb, yb, mb = chunk
        return round(s, xb, yb, params, kernel=kernel, n_iter=n_iter, mask=mb, early_exit=early_exit), None

    state, _ = lax.scan(body, state, xs)
    return state


def decision_function(state: SVMState, params: SVMParams, X: ArrayLike, *, kernel: str) -> jax.Array:
    """f(x) = sum_i alpha_i y_i K(x_i, x) - rho over active samples; X: (m, d) -> (m,)."""
    X = jnp.asarray(X, state.X.dtype)
    K = kernel_matrix(params, X, state.X, kernel=kernel)
    coef = jnp.where(state.active, state.alpha * state.y, 0.0)
    return K @ coef - state.rho


def dual_objective(state: SVMState) -> jax.Array:
    """libsvm's dual objective 1/2 a^T Q a - e^T a = 1/2 a^T (G - e), ()."""
    return 0.5 * jnp.sum(jnp.where(state.active, state.alpha * (state.grad - 1.0), 0.0))
