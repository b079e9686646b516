"""sklearn-style ASVM estimator over the core (``jaxsal.svm.core``), one-vs-one.

``ASVMClassifier`` is a drop-in for ``sklearn.svm.SVC`` on streams: ``fit``
streams the training set once through Algorithm 2, ``partial_fit``
continues the stream. Multi-class is one-vs-one, as libsvm: one binary
buffer per class pair, fed the sub-stream of its two classes in arrival
order.

Rounds. A pair retrains after every ``round_size`` samples *of its own
sub-stream* (Algorithm 2's Step 2 "retraining process"), then runs Step 3.
``round_size=1`` is the paper literally. With one-sample rounds a non-SV is
dropped after l = 4 later arrivals, before the model has moved: early in a
stream the solution is a poor estimate of the final one, so samples that
would be SVs of the final model are purged (linear BUPA liver at libsvm's C:
about 10 points below libsvm, see ``experiments/results/svm_tables.md``).
Rounds of k samples give each non-SV ``l k`` arrivals to become an SV
before it leaves. The default, ``round_size=64``, is the recommended size,
chosen without test data by ``experiments/svm_tables.py --pilot`` (the
smallest of k = 1, 4, 16, 64 whose validation accuracy is within 1 point
of libsvm's on every row of Tables 1-2; the worst rows were 10, 6.4, 3.0
and 0.3 points below libsvm, see ``experiments/results/svm_tables.md``).
With l = 4 a non-SV then stays for 256 later arrivals of its pair: on
streams of a few hundred samples Algorithm 2 removes little before the
end, and the accuracy is close to an SVM on everything seen.

Pieces equal the whole. ``partial_fit`` calls that cut the stream anywhere
give exactly the stream state of one ``fit`` on the concatenation: rounds
are counted per pair across calls (a pair's samples that do not fill a
round wait, on the host, for the next call), and a pair with no sample in
a round has an *empty round*, which is skipped (no retraining, no r
counting). The estimator keeps two states per pair: ``stream_states_``,
Algorithm 2's carried state at the last round boundary, and ``states_``,
the model it predicts with: the stream state with the waiting samples
added and retrained to tol (``final_iter`` SMO updates at most, no Step 3).
The model is recomputed from the stream state at every call, never carried,
so it does not change the stream.

Speed. A ``fit`` / ``partial_fit`` is one compiled call: ``lax.scan`` over
the rounds of each pair inside a ``jax.vmap`` over the pairs, then the
model. :func:`stream_pairs` is that call's traced body; it vmaps over
``SVMParams`` too (a (C, gamma, l) grid in one call, see
``experiments/svm_tables.py``). Under the vmap, each round's retraining
runs the pairs in lockstep only while many are unconverged and finishes the
slow ones in ever smaller batches (``jaxsal.svm.core``'s batching rule).
Round counts are bucketed (at least 8, powers of two, then multiples of
64) so that streams of nearby lengths share a compilation; the padding
rounds are empty rounds.

On CPU, XLA runs a while loop one kernel per operation per trip unless its
body moves under 1 KiB, so an SMO update on a 256-slot buffer costs ~25
small kernel launches (~2.5 us). Starting Python with
``XLA_FLAGS=--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000``
makes XLA:CPU emit every while loop as one kernel: fits are up to ~2x
faster (linear BUPA liver 39.5 -> 21.3 ms; letter's 325 pairs unchanged)
with bit-identical results (``experiments/svm_tables.py`` runs with it and
measures both). It is a process-wide setting, read when JAX starts its CPU
backend, so the library does not set it; on the tracker (640x360, N = 256)
it made no difference beyond the machine's noise.
"""

from __future__ import annotations

import functools
from itertools import combinations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsal.svm import core

__all__ = ["ASVMClassifier", "pair_rounds", "stream_pairs", "decision_pairs", "ovo_vote"]


def _bucket(R: int) -> int:
    if R <= 8:
        return 8
    if R <= 64:
        return 1 << (R - 1).bit_length()
    return -(-R // 64) * 64


def pair_rounds(X, code, pairs, round_size, pending=None):
    """Per-pair sub-streams cut into whole rounds, and what is left over.

    Args:
        X: (n, d) new samples. code: (n,) class index into the classes.
        pairs: list of P class-index pairs (a, b); a is +1, b is -1.
        round_size: k, samples per round. pending: None or (Xp (P, k, d),
            yp (P, k), np (P,)) samples of each pair waiting from earlier
            calls; they come first.

    Returns:
        ``(Xs (P, R k, d), ys (P, R k), ms (P, R k) bool)``: every pair's
        whole rounds (R bucketed, padding masked), and the new pending
        triple, each pair's last ``(np + n_pair) % k`` samples.
    """
    X = np.asarray(X)
    k = int(round_size)
    P, d = len(pairs), X.shape[1]
    if pending is None:
        pending = (np.zeros((P, k, d), X.dtype), np.ones((P, k), X.dtype), np.zeros(P, int))
    Xp, yp, npend = pending
    seqs = []
    for p, (a, b) in enumerate(pairs):
        rows = np.flatnonzero((code == a) | (code == b))
        sx = np.concatenate([Xp[p, : npend[p]], X[rows]])
        sy = np.concatenate([yp[p, : npend[p]], np.where(code[rows] == a, 1.0, -1.0).astype(X.dtype)])
        seqs.append((sx, sy))
    full = [len(sy) // k for _, sy in seqs]
    L = _bucket(max(full)) * k
    Xs = np.zeros((P, L, d), X.dtype)
    ys = np.ones((P, L), X.dtype)
    ms = np.zeros((P, L), bool)
    nXp, nyp, nn = np.zeros((P, k, d), X.dtype), np.ones((P, k), X.dtype), np.zeros(P, int)
    for p, ((sx, sy), f) in enumerate(zip(seqs, full)):
        n = f * k
        Xs[p, :n], ys[p, :n], ms[p, :n] = sx[:n], sy[:n], True
        nn[p] = len(sy) - n
        nXp[p, : nn[p]], nyp[p, : nn[p]] = sx[n:], sy[n:]
    return Xs, ys, ms, (nXp, nyp, nn)


def stream_pairs(states, Xs, ys, ms, Xp, yp, mp, params, *, kernel, n_iter, final_iter, round_size,
                 early_exit):
    """Advance every pair's stream and build the models (traced; jit / vmap it).

    Args:
        states: SVMState with a leading pair axis P (the stream states).
        Xs: (P, R k, d) whole rounds; ys: (P, R k) +-1; ms: (P, R k) bool.
        Xp: (P, k, d) samples waiting for a round; yp: (P, k); mp: (P, k) bool.
        params: SVMParams shared by the pairs (vmap this function over a
            leading params axis for a grid).
        kernel, n_iter, round_size, early_exit: as ``core.stream`` (static).
        final_iter: static cap of the models' final retraining.

    Returns:
        ``(stream_states, model_states)``, both with the leading pair axis.
    """
    def one(s, X, y, m, xp, ypp, mpp):
        s = core.stream(s, X, y, params, kernel=kernel, n_iter=n_iter, round_size=round_size, mask=m,
                        early_exit=early_exit)
        model = core.add_samples(s, xp, ypp, params, kernel=kernel, mask=mpp)
        if final_iter:
            model = core.fit_steps(model, params, kernel=kernel, n_iter=final_iter, early_exit=early_exit)
        return s, model

    return jax.vmap(one)(states, Xs, ys, ms, Xp, yp, mp)


def decision_pairs(states, params, X, *, kernel):
    """One-vs-one decision values (traced): states with pair axis P, X (m, d) -> (m, P)."""
    return jax.vmap(lambda s: core.decision_function(s, params, X, kernel=kernel))(states).T


def ovo_vote(dec, pairs, n_classes):
    """libsvm's one-vs-one vote: dec (m, P) (> 0 votes a of pair (a, b)) -> votes, confidences (m, K)."""
    dec = np.asarray(dec)
    votes = np.zeros((dec.shape[0], n_classes))
    conf = np.zeros((dec.shape[0], n_classes))
    for p, (a, b) in enumerate(pairs):
        win_a = dec[:, p] > 0
        votes[:, a] += win_a
        votes[:, b] += ~win_a
        conf[:, a] += dec[:, p]
        conf[:, b] -= dec[:, p]
    return votes, conf


@functools.partial(jax.jit, static_argnames=("n_pairs", "capacity", "dim", "dtype"))
def _empty_states(n_pairs: int, capacity: int, dim: int, dtype) -> core.SVMState:
    """``n_pairs`` empty buffers (:func:`jaxsal.svm.core.init`) stacked, in one compiled call
    (built op by op they cost a dispatch per field: ~2 ms of a small ``fit``)."""
    s0 = core.init(capacity, dim, dtype=dtype)
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (n_pairs,) + a.shape), s0)


_advance = jax.jit(stream_pairs, static_argnames=("kernel", "n_iter", "final_iter", "round_size", "early_exit"))
_decide = jax.jit(decision_pairs, static_argnames=("kernel",))


class ASVMClassifier:
    """Adaptive SVM classifier (Chen et al. 2013, Algorithm 2), one-vs-one.

    Args:
        kernel: "rbf" (K = exp(-gamma ||x - y||^2)) or "linear".
        C: box constraint. gamma: RBF width (the paper's p); "scale" =
            1 / (d Var(X)) from the first call's X (as sklearn; pass a number
            when streaming in pieces).
        budget: buffer capacity B per class pair (>= round_size).
        l: Algorithm 2 threshold (a sample leaves after l non-SV rounds).
        round_size: samples of a pair's sub-stream per retraining round
            (1 = the paper literally; 64 recommended, see the module docstring).
        n_iter: SMO pair updates per round (the cap if ``early_exit``).
        final_iter: cap of the model's final retraining (waiting samples
            added, no Step 3).
        early_exit: retrain each round to tol (the paper's "retraining"),
            n_iter as the cap; False: exactly n_iter updates per round.
        tol: KKT tolerance (libsvm's eps), absolute on G = y f(x) - 1.
        dtype: "float32" (default) or "float64" (needs ``jax_enable_x64``);
            with large C the gradients grow like C, and float32 cannot
            resolve tol = 1e-3 any more (the SMO then runs to its cap).

    Example:
        >>> from sklearn.datasets import make_blobs
        >>> X, y = make_blobs(60, centers=3, random_state=0)
        >>> clf = ASVMClassifier(C=10.0, gamma=0.5, budget=64).fit(X, y)
        >>> float(clf.score(X, y)) > 0.9
        True
    """

    def __init__(self, kernel="rbf", C=1.0, gamma="scale", budget=256, l=4.0, round_size=64, n_iter=1000,
                 final_iter=2000, early_exit=True, tol=1e-3, dtype="float32", decision_function_shape="ovr"):
        self.kernel = kernel
        self.C = C
        self.gamma = gamma
        self.budget = budget
        self.l = l
        self.round_size = round_size
        self.n_iter = n_iter
        self.final_iter = final_iter
        self.early_exit = early_exit
        self.tol = tol
        self.dtype = dtype
        self.decision_function_shape = decision_function_shape

    _PARAMS = ("kernel", "C", "gamma", "budget", "l", "round_size", "n_iter", "final_iter", "early_exit",
               "tol", "dtype", "decision_function_shape")

    def get_params(self, deep=True):
        """Constructor arguments, as sklearn."""
        del deep
        return {k: getattr(self, k) for k in self._PARAMS}

    def set_params(self, **params):
        """Set constructor arguments, as sklearn."""
        for k, v in params.items():
            if k not in self._PARAMS:
                raise ValueError(f"invalid parameter {k!r}")
            setattr(self, k, v)
        return self

    def __repr__(self):
        return f"ASVMClassifier({', '.join(f'{k}={v!r}' for k, v in self.get_params().items())})"

    # -- training ---------------------------------------------------------------
    def _setup(self, X, classes):
        if self.kernel not in ("rbf", "linear"):
            raise ValueError(f"kernel must be 'rbf' or 'linear', got {self.kernel!r}")
        if not 1 <= int(self.round_size) <= int(self.budget):
            raise ValueError(f"round_size must be in [1, budget], got {self.round_size}")
        self.classes_ = np.unique(np.asarray(classes))
        if self.classes_.size < 2:
            raise ValueError("need at least two classes")
        if isinstance(self.gamma, str):
            if self.gamma != "scale":
                raise ValueError(f"gamma must be a number or 'scale', got {self.gamma!r}")
            var = float(np.var(X))
            self._gamma = 1.0 / (X.shape[1] * var) if var > 0 else 1.0
        else:
            self._gamma = float(self.gamma)
        self.n_features_in_ = X.shape[1]
        self.pairs_ = list(combinations(range(self.classes_.size), 2))
        dt = jnp.dtype(self.dtype)
        if dt == jnp.float64 and not jax.config.jax_enable_x64:
            raise ValueError("dtype='float64' needs jax.config.update('jax_enable_x64', True)")
        self._np_dtype = np.dtype(dt.name)
        self.stream_states_ = _empty_states(len(self.pairs_), int(self.budget), X.shape[1], dt)
        self._pending = None

    def _params(self):
        dt = self._np_dtype  # NumPy scalars: the compiled calls take them without a device_put each
        return core.SVMParams(C=np.asarray(self.C, dt), gamma=np.asarray(self._gamma, dt),
                              l=np.asarray(self.l, dt), tol=np.asarray(self.tol, dt))

    def partial_fit(self, X, y, classes=None):
        """Stream (X, y) through Algorithm 2, continuing from the last call (one compiled call).

        Args:
            X: (n, d). y: (n,) labels in ``classes``.
            classes: all labels; required on the first call.

        Returns:
            self.
        """
        X = np.asarray(X, np.float64)
        y = np.asarray(y)
        if X.ndim != 2 or y.shape != (X.shape[0],):
            raise ValueError(f"X must be (n, d) and y (n,), got {X.shape}, {y.shape}")
        if not hasattr(self, "stream_states_"):
            if classes is None:
                raise ValueError("classes must be given on the first call to partial_fit")
            self._setup(X, classes)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(f"expected {self.n_features_in_} features, got {X.shape[1]}")
        code = np.searchsorted(self.classes_, y)
        if np.any(code >= self.classes_.size) or np.any(self.classes_[np.minimum(code, self.classes_.size - 1)] != y):
            raise ValueError("y has labels not in classes")
        k = int(self.round_size)
        Xs, ys, ms, self._pending = pair_rounds(X.astype(self._np_dtype), code, self.pairs_, k, self._pending)
        Xp, yp, npend = self._pending
        mp = np.arange(k)[None, :] < npend[:, None]
        self.stream_states_, self.states_ = _advance(
            self.stream_states_, Xs, ys, ms, Xp, yp, mp, self._params(), kernel=self.kernel,
            n_iter=int(self.n_iter), final_iter=int(self.final_iter), round_size=k,
            early_exit=bool(self.early_exit))
        return self

    def fit(self, X, y):
        """Forget the past and stream (X, y) once, in order."""
        for a in ("stream_states_", "states_", "classes_"):
            if hasattr(self, a):
                delattr(self, a)
        return self.partial_fit(X, y, classes=np.unique(np.asarray(y)))

    # -- prediction -------------------------------------------------------------
    def _pair_decisions(self, X):
        if not hasattr(self, "states_"):
            raise ValueError("ASVMClassifier is not fitted")
        X = np.asarray(X, self._np_dtype)
        return np.asarray(_decide(self.states_, self._params(), X, kernel=self.kernel))

    def decision_function(self, X):
        """Binary: (n,), > 0 means classes_[1] (as SVC). Multi-class: (n, P)
        one-vs-one values (pair (a, b), > 0 votes a) for shape "ovo", else
        sklearn's (n, K) "ovr" transform of votes and confidences."""
        dec = self._pair_decisions(X)
        if self.classes_.size == 2:
            return -dec[:, 0]
        if self.decision_function_shape == "ovo":
            return dec
        votes, conf = ovo_vote(dec, self.pairs_, self.classes_.size)
        return votes + conf / (3.0 * (np.abs(conf) + 1.0))

    def predict(self, X):
        """Labels by one-vs-one voting (ties: lowest class index, libsvm)."""
        votes, _ = ovo_vote(self._pair_decisions(X), self.pairs_, self.classes_.size)
        return self.classes_[np.argmax(votes, axis=1)]

    def score(self, X, y):
        """Mean accuracy."""
        return float(np.mean(self.predict(X) == np.asarray(y)))

    @property
    def n_support_(self):
        """(P,) support vectors of each pair's model."""
        return np.asarray(jax.vmap(lambda s: jnp.sum(core.support_mask(s, self._params())))(self.states_))

    @property
    def n_kept_(self):
        """(P,) samples in each pair's model (the stream's training set plus waiting samples)."""
        return np.asarray(jnp.sum(self.states_.active, axis=-1))
