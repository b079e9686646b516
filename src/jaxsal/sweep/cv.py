"""Cross-validation over sequences: choose a setting on some sequences, score it on the others.

A parameter search that scores its winner on the sequences it was chosen on
reports an optimistic number. Here the sequences are split into ``K`` folds
(seeded shuffle; ``K`` = number of sequences is leave-one-sequence-out). For
each fold the setting with the best mean score on the *other* folds is
chosen and scored on the held-out fold, so no held-out sequence ever
influences its fold's choice. The cross-validated score is the mean over
sequences of the held-out score each received (each sequence is held out
exactly once); the final choice is the best setting on all sequences, and
its all-data score is reported beside the cross-validated one, never instead.

Everything here is NumPy on a ``(P, S)`` score table (from
:func:`jaxsal.sweep.evaluate_params`), so folds cost no tracking.

Example:
    >>> import numpy as np
    >>> scores = np.array([[0.5, 0.5, 0.9, 0.1], [0.6, 0.6, 0.2, 0.2]])
    >>> cv = cross_validate(scores, ["a", "b", "c", "d"], k=2, seed=0)
    >>> len(cv.folds), cv.final
    (2, 0)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

__all__ = ["CrossValidation", "folds", "cross_validate"]


def folds(n_sequences: int, k: int | None = None, seed: int = 0) -> list[np.ndarray]:
    """``k`` folds of sequence indices ``0..n-1`` (seeded shuffle, sizes differ by at most one).

    Args:
      n_sequences: ``S`` (at least 2).
      k: number of folds, ``2 <= k <= S``; ``None`` or ``S``: leave one sequence out.
      seed: shuffle seed (``numpy.random.default_rng``).

    Returns:
      ``k`` sorted index arrays that partition ``range(S)``.
    """
    if n_sequences < 2:
        raise ValueError(f"cross-validation needs at least 2 sequences, got {n_sequences}")
    k = n_sequences if k is None else int(k)
    if not 2 <= k <= n_sequences:
        raise ValueError(f"folds must be between 2 and the number of sequences ({n_sequences}), got {k}")
    order = np.random.default_rng(seed).permutation(n_sequences)
    return [np.sort(part) for part in np.array_split(order, k)]


@dataclasses.dataclass
class CrossValidation:
    """The outcome of :func:`cross_validate`.

    Attributes:
      folds: the held-out sequence names of each fold.
      chosen: index of the setting chosen on each fold's training sequences.
      train: its mean score on those training sequences.
      held_out: its mean score on the fold's held-out sequences.
      per_sequence: ``{sequence: held-out score}`` (each sequence once).
      score: the cross-validated score, the mean of ``per_sequence``.
      fold_mean: the mean of ``held_out`` over folds (equal to ``score`` for
        leave-one-out and equal-sized folds).
      final: the setting chosen on all sequences; ``final_score`` its all-data mean.
    """

    folds: list[list[str]]
    chosen: list[int]
    train: list[float]
    held_out: list[float]
    per_sequence: dict[str, float]
    score: float
    fold_mean: float
    final: int
    final_score: float

    def as_dict(self) -> dict:
        """JSON-ready."""
        return dataclasses.asdict(self)


def _best(scores: np.ndarray, cols: np.ndarray) -> tuple[int, float]:
    """The setting with the highest mean over ``cols`` (lowest index on ties) and that mean."""
    means = np.mean(scores[:, cols], axis=1)
    means = np.where(np.isfinite(means), means, -np.inf)
    p = int(np.argmax(means))
    return p, float(means[p])


def cross_validate(scores: np.ndarray, sequences: Sequence[str], *, k: int | None = None, seed: int = 0,
                   fold_indices: Sequence[np.ndarray] | None = None) -> CrossValidation:
    """K-fold (or leave-one-sequence-out) selection of a setting, scored on held-out sequences.

    Args:
      scores: ``(P, S)`` per-setting, per-sequence scores (higher is better,
        e.g. :attr:`SweepResult.auc`).
      sequences: the ``S`` sequence names.
      k, seed: folds (see :func:`folds`); ignored when ``fold_indices`` is given.
      fold_indices: explicit folds (index arrays partitioning ``range(S)``).

    Returns:
      :class:`CrossValidation`.
    """
    scores = np.asarray(scores, np.float64)
    names = list(sequences)
    if scores.ndim != 2 or scores.shape[1] != len(names) or scores.shape[0] < 1:
        raise ValueError(f"scores must be (P, S) with S = {len(names)} sequences, got {scores.shape}")
    parts = folds(len(names), k, seed) if fold_indices is None else [np.asarray(f, int) for f in fold_indices]
    covered = np.sort(np.concatenate(parts))
    if not np.array_equal(covered, np.arange(len(names))):
        raise ValueError("folds must partition the sequences")
    chosen, train, held, per_seq = [], [], [], {}
    for test in parts:
        train_cols = np.setdiff1d(np.arange(len(names)), test)
        p, tr = _best(scores, train_cols)
        chosen.append(p)
        train.append(tr)
        held.append(float(np.mean(scores[p, test])))
        per_seq.update({names[i]: float(scores[p, i]) for i in test})
    final, final_score = _best(scores, np.arange(len(names)))
    return CrossValidation(
        folds=[[names[i] for i in f] for f in parts], chosen=chosen, train=train, held_out=held,
        per_sequence={n: per_seq[n] for n in names}, score=float(np.mean(list(per_seq.values()))),
        fold_mean=float(np.mean(held)), final=final, final_score=final_score,
    )
