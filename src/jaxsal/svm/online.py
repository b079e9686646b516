"""Exact incremental/decremental SVM (Cauwenberghs & Poggio, NIPS 2001) in NumPy.

The paper's "Online" baseline (its reference [12]). A reference
implementation, float64, one sample at a time, with the adiabatic
bookkeeping of the margin set S (g_i = 0, 0 <= a_i <= C), error set E
(g_i < 0, a_i = C) and reserve set R (g_i > 0, a_i = 0), where

    g_i = sum_j Q_ij a_j + y_i b - 1 = y_i f(x_i) - 1,  Q_ij = y_i y_j K_ij,

subject to sum_i y_i a_i = 0. Adding sample c raises a_c from 0 while the
KKT conditions of all other samples are kept by moving a_S and b along
[db; da_S] = beta da_c, beta = -R [y_c; Q_Sc] (R the inverse of the
bordered matrix [[0, y_S^T], [y_S, Q_SS]]), until the first set change:
c reaches g_c = 0 (joins S) or a_c = C (joins E), a margin vector reaches
0 or C, or an E / R vector reaches g = 0. R is updated by bordering
(expand) and by the rank-one contraction; with S empty only b moves.
Removal (``remove``) lowers a_c to 0 the same way.

Degenerate data (duplicate rows, more margin vectors than the linear
kernel's rank; UCI data have both): a sample whose row is a linear
combination of the margin rows has sensitivity gamma = 0 exactly, so with
|beta|, |gamma| below ``eps_dir`` treated as 0 it never joins S and the
bordered matrix stays invertible. An optional ridge ``tau`` on the diagonal
of Q (default 0) is available; it makes the problem strictly convex but the
inverse ill-conditioned.
The solution after each ``add`` equals a batch SVC on the samples seen so
far (tests/test_online_svm.py), its bias is ``b`` (f = sum a y K + b).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

__all__ = ["IncrementalSVM", "OnlineSVC"]

_R, _S, _E = 0, 1, 2


class IncrementalSVM:
    """Binary exact incremental/decremental SVM, labels +-1.

    Args:
        C: box constraint. kernel: "rbf" (exp(-gamma ||x - y||^2)) or "linear".
        gamma: RBF width. tau: diagonal ridge on Q. eps: tolerance of the
            set tests. eps_dir: sensitivities |beta|, |gamma| below this are
            treated as 0 (a duplicate of a margin vector has gamma ~ tau;
            counting it would cycle through zero-length steps).

    Example:
        >>> m = IncrementalSVM(C=1.0, kernel="linear")
        >>> for x, t in [([0.0], -1), ([2.0], 1), ([3.0], 1)]:
        ...     _ = m.add(np.array(x), t)
        >>> [float(v) for v in np.sign(m.decision_function(np.array([[0.5], [1.5]])))]
        [-1.0, 1.0]
    """

    def __init__(self, C=1.0, kernel="rbf", gamma=1.0, tau=0.0, eps=1e-10, eps_dir=1e-9):
        if kernel not in ("rbf", "linear"):
            raise ValueError(f"kernel must be 'rbf' or 'linear', got {kernel!r}")
        self.C, self.kernel, self.gamma, self.tau, self.eps = float(C), kernel, float(gamma), tau, eps
        self.eps_dir = eps_dir
        self.n = 0
        self._cap = 0
        self.X = np.zeros((0, 0))
        self.y = np.zeros(0)
        self.alpha = np.zeros(0)
        self.g = np.zeros(0)
        self.K = np.zeros((0, 0))
        self.set = np.zeros(0, np.int8)
        self.alive = np.zeros(0, bool)
        self.b = 0.0
        self.S: list[int] = []
        self._skip: set[int] = set()
        self._zero: dict[int, int] = {}
        self.Rinv: np.ndarray | None = None
        self.n_events = 0

    # -- kernel -----------------------------------------------------------------
    def _k(self, A, B):
        dot = A @ B.T
        if self.kernel == "linear":
            return dot
        sq = np.sum(A * A, 1)[:, None] + np.sum(B * B, 1)[None, :] - 2 * dot
        return np.exp(-self.gamma * np.maximum(sq, 0.0))

    def _grow(self, d):
        cap = max(16, 2 * self._cap)
        X = np.zeros((cap, d))
        K = np.zeros((cap, cap))
        if self.n:
            X[: self.n] = self.X[: self.n]
        K[: self.n, : self.n] = self.K[: self.n, : self.n]
        pad = cap - self._cap
        self.X, self.K, self._cap = X, K, cap
        self.y = np.concatenate([self.y, np.ones(pad)])
        self.alpha = np.concatenate([self.alpha, np.zeros(pad)])
        self.g = np.concatenate([self.g, np.zeros(pad)])
        self.set = np.concatenate([self.set, np.zeros(pad, np.int8)])
        self.alive = np.concatenate([self.alive, np.zeros(pad, bool)])

    def _Q(self, rows, cols):
        n = self.n
        Q = self.K[:n][:, cols][rows] * self.y[rows][:, None] * self.y[cols][None, :]
        return Q + self.tau * (np.asarray(rows)[:, None] == np.asarray(cols)[None, :])

    # -- margin-set inverse -------------------------------------------------------
    def _rebuild(self):
        if not self.S:
            self.Rinv = None
            return
        S = np.array(self.S)
        M = np.zeros((len(S) + 1, len(S) + 1))
        M[0, 1:] = M[1:, 0] = self.y[S]
        M[1:, 1:] = self._Q(S, S)
        self.Rinv = np.linalg.inv(M)

    def _beta(self, c):
        S = np.array(self.S)
        v = np.concatenate([[self.y[c]], self._Q(S, [c])[:, 0]])
        return -self.Rinv @ v

    def _expand(self, k, force=True):
        """Border R with sample k; False (k not added) if k is numerically
        dependent on the margin rows and not ``force``."""
        if not self.S:
            qkk = self._Q([k], [k])[0, 0]
            yk = self.y[k]
            self.Rinv = np.array([[-qkk, yk], [yk, 0.0]])
        else:
            S = np.array(self.S)
            qkk = self._Q([k], [k])[0, 0]

            def schur():
                beta = self._beta(k)
                return beta, qkk + self._Q([k], S)[0] @ beta[1:] + self.y[k] * beta[0]

            beta, gk = schur()
            if gk < 1e-5 * (1.0 + abs(qkk)):  # suspicious: recheck with a fresh inverse
                self._rebuild()
                beta, gk = schur()
            if gk < 1e-8 * (1.0 + abs(qkk)):
                if not force:
                    return False
                gk = max(gk, 1e-8 * (1.0 + abs(qkk)))
            n = len(S) + 1
            R = np.zeros((n + 1, n + 1))
            R[:n, :n] = self.Rinv
            u = np.concatenate([beta, [1.0]])
            self.Rinv = R + np.outer(u, u) / gk
        self.S.append(k)
        self.set[k] = _S
        return True

    def _contract(self, k, new_set):
        p = self.S.index(k) + 1
        if len(self.S) == 1:
            self.Rinv = None
        else:
            R = self.Rinv
            keep = np.r_[0:p, p + 1:R.shape[0]]
            self.Rinv = R[np.ix_(keep, keep)] - np.outer(R[keep, p], R[p, keep]) / R[p, p]
        self.S.pop(p - 1)
        self.set[k] = new_set

    # -- adiabatic moves ----------------------------------------------------------
    def _others(self, c, which):
        idx = np.flatnonzero(self.alive[: self.n] & (self.set[: self.n] == which))
        idx = idx[idx != c]
        return idx[~np.isin(idx, list(self._skip))] if self._skip else idx

    def _b_move(self, c, direction):
        """S empty: only b moves. direction +1 raises g_c (add); 0: either way."""
        best = (np.inf, None, None)
        for sg in ([self.y[c]] if direction > 0 else [1.0, -1.0]):
            dg = self.y[: self.n] * sg  # dg_i / dt, db = sg t
            if direction > 0 and self.g[c] < 0:
                best = min(best, (-self.g[c], c, sg), key=lambda t: t[0])
            for i in self._others(c, _E):
                if dg[i] > 0:
                    best = min(best, (-self.g[i] / dg[i], i, sg), key=lambda t: t[0])
            for i in self._others(c, _R):
                if dg[i] < 0:
                    best = min(best, (-self.g[i] / dg[i], i, sg), key=lambda t: t[0])
        t, i, sg = best
        if i is None:
            raise RuntimeError("no feasible bias move (single class with a_c > 0)")
        t = max(t, 0.0)
        self.b += sg * t
        self.g[: self.n] += self.y[: self.n] * sg * t
        self.g[i] = 0.0
        if self.set[i] != _S or i == c:
            self._expand(i)
        return i

    def _move(self, c, d):
        """Move a_c in direction d (+1 add, -1 remove) until the next event.

        Returns True when c has reached its final set.
        """
        self.n_events += 1
        if not self.S:
            hit = self._b_move(c, d)
            return d > 0 and hit == c
        S = np.array(self.S)
        beta = self._beta(c)
        n = self.n
        gam = self._Q(np.arange(n), [c])[:, 0] + self._Q(np.arange(n), S) @ beta[1:] + self.y[:n] * beta[0]
        gam[S] = 0.0
        cands = []  # (step, index, kind)
        if d > 0:
            if gam[c] > self.eps_dir:
                cands.append((-self.g[c] / gam[c], c, "c_S"))
            cands.append((self.C - self.alpha[c], c, "c_E"))
        else:
            cands.append((self.alpha[c], c, "c_out"))
        bs = beta[1:] * d
        for s, bv in zip(S, bs):
            if bv > self.eps_dir:
                cands.append(((self.C - self.alpha[s]) / bv, s, "S_E"))
            elif bv < -self.eps_dir:
                cands.append((-self.alpha[s] / bv, s, "S_R"))
        gd = gam * d
        for i in self._others(c, _E):
            if gd[i] > self.eps_dir:
                cands.append((-self.g[i] / gd[i], i, "to_S"))
        for i in self._others(c, _R):
            if gd[i] < -self.eps_dir:
                cands.append((-self.g[i] / gd[i], i, "to_S"))
        step, i, kind = min(cands, key=lambda t: t[0])
        if step <= 1e-12 and kind in ("to_S", "S_R", "S_E"):
            # Degenerate (zero-length) pivot: a sample bouncing in and out of S
            # at g = 0 would cycle forever; after 2 bounces it stays where it is.
            self._zero[i] = self._zero.get(i, 0) + 1
            if self._zero[i] >= 2:
                self._skip.add(i)
        step = max(step, 0.0) * d
        self.alpha[c] += step
        self.alpha[S] += beta[1:] * step
        self.b += beta[0] * step
        self.g[:n] += gam * step
        if kind == "c_S":
            self.g[c] = 0.0
            self._expand(c)
            return True
        if kind == "c_E":
            self.alpha[c] = self.C
            self.set[c] = _E
            return True
        if kind == "c_out":
            self.alpha[c] = 0.0
            return True
        if kind == "S_E":
            self.alpha[i] = self.C
            self._contract(i, _E)
        elif kind == "S_R":
            self.alpha[i] = 0.0
            self._contract(i, _R)
        else:
            self.g[i] = 0.0
            if not self._expand(i, force=False):
                # Dependent on S: its g moves with S (gamma = 0 up to rounding);
                # it keeps its set and is not a candidate again in this move.
                self._skip.add(i)
        return False

    def _refresh(self):
        n = self.n
        a = self.alpha[:n] * self.y[:n]
        self.g[:n] = self.y[:n] * (self.K[:n, :n] @ a + self.b) + self.tau * self.alpha[:n] - 1.0
        self.g[:n][~self.alive[:n]] = 0.0

    def add(self, x, y):
        """Add one sample (x: (d,), y: +-1) and restore the exact optimum."""
        x = np.asarray(x, np.float64).ravel()
        if self.n == self._cap:
            self._grow(x.size)
        c = self.n
        self.X[c] = x
        self.y[c] = 1.0 if y > 0 else -1.0
        self.alive[c] = True
        kc = self._k(x[None], self.X[: c + 1])[0]
        self.K[c, : c + 1] = kc
        self.K[: c + 1, c] = kc
        self.n += 1
        self.alpha[c] = 0.0
        self.g[c] = self.y[c] * (self.K[c, : c + 1] @ (self.alpha[: c + 1] * self.y[: c + 1]) + self.b) - 1
        self.set[c] = _R
        self._skip, self._zero = set(), {}
        guard = 0
        while self.g[c] < -self.eps and self.set[c] == _R:
            if self._move(c, +1):
                break
            guard += 1
            if guard > 50 * self.n + 100:
                raise RuntimeError("incremental SVM did not terminate")
        if self.n % 50 == 0:
            self._rebuild()
        self._refresh()
        return self

    def remove(self, c):
        """Decrement: remove sample c (index in insertion order)."""
        if not self.alive[c]:
            raise ValueError(f"sample {c} was already removed")
        if self.set[c] == _S:
            self._contract(c, _R if self.alpha[c] <= 0 else _E)
        self._skip, self._zero = set(), {}
        guard = 0
        while self.alpha[c] > 0:
            if self._move(c, -1):
                break
            guard += 1
            if guard > 50 * self.n + 100:
                raise RuntimeError("decremental SVM did not terminate")
        self.alpha[c] = 0.0
        self.alive[c] = False
        self.set[c] = _R
        self._refresh()
        return self

    def fit(self, X, y):
        """Add the rows of X one at a time, in order."""
        for x, t in zip(np.asarray(X), np.asarray(y)):
            self.add(x, t)
        return self

    def decision_function(self, X):
        """f(x) = sum_i a_i y_i K(x_i, x) + b, X: (m, d) -> (m,)."""
        sv = np.flatnonzero(self.alpha[: self.n] > 0)
        if sv.size == 0:
            return np.full(len(X), self.b)
        return self._k(np.asarray(X, np.float64), self.X[sv]) @ (self.alpha[sv] * self.y[sv]) + self.b

    def dual_objective(self):
        """1/2 a^T Q a - e^T a (without the ridge)."""
        n = self.n
        a = self.alpha[:n] * self.y[:n]
        return 0.5 * a @ self.K[:n, :n] @ a - self.alpha[:n].sum()

    @property
    def n_support(self):
        """Number of samples with a > 0."""
        return int(np.sum(self.alpha[: self.n] > 0))


class OnlineSVC:
    """One-vs-one wrapper of IncrementalSVM (libsvm's multi-class scheme)."""

    def __init__(self, C=1.0, kernel="rbf", gamma=1.0):
        self.C, self.kernel, self.gamma = C, kernel, gamma

    def fit(self, X, y):
        """Stream the samples one at a time into every pair model of their class."""
        X = np.asarray(X, np.float64)
        y = np.asarray(y)
        self.classes_ = np.unique(y)
        self.pairs_ = list(combinations(range(self.classes_.size), 2))
        self.models_ = [IncrementalSVM(self.C, self.kernel, self.gamma) for _ in self.pairs_]
        code = np.searchsorted(self.classes_, y)
        for x, t in zip(X, code):
            for m, (a, b) in zip(self.models_, self.pairs_):
                if t == a or t == b:
                    m.add(x, 1 if t == a else -1)
        return self

    def predict(self, X):
        """One-vs-one voting."""
        votes = np.zeros((len(X), self.classes_.size))
        for m, (a, b) in zip(self.models_, self.pairs_):
            win = m.decision_function(X) > 0
            votes[:, a] += win
            votes[:, b] += ~win
        return self.classes_[np.argmax(votes, 1)]

    def score(self, X, y):
        """Mean accuracy."""
        return float(np.mean(self.predict(X) == np.asarray(y)))

    @property
    def n_support(self):
        """Support vectors summed over pairs."""
        return sum(m.n_support for m in self.models_)
