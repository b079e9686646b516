"""Cross-validated gradient search: the sweep's sequence folds, one search per fold, scored held out.

A random search draws its settings without looking at the data, so one
``(P, S)`` table serves every fold (:func:`jaxsal.sweep.cross_validate`). A
gradient search looks at the sequences it descends on, so each fold gets its
own :func:`~jaxsal.tune.descent.search` on the other folds' sequences; its best
iterate (by true mean AUC on those) is scored on the held-out fold with
:func:`jaxsal.sweep.evaluate_params`. The folds are
:func:`jaxsal.sweep.folds` ``(S, k, fold_seed)``, exactly those of
``jaxsal sweep --folds k --fold-seed fold_seed``, and the result is the
sweep's :class:`~jaxsal.sweep.CrossValidation` (``chosen[i]`` indexes fold
``i``'s ``iterates``; ``final`` the all-data search's). The all-data search
(``final=True``) gives the setting to use; its score is reported beside the
cross-validated one, never instead.

Example:
    >>> import jax
    >>> from jaxsal import datasets, presets, synthetic
    >>> from jaxsal.tune import cv, descent
    >>> clips = [synthetic.synthetic_clip(seed=i, n_frames=5, height=48, width=64) for i in range(2)]
    >>> seqs = [datasets.Sequence(f"c{i}", None, None, c.boxes, (), c.boxes[0], 5) for i, c in enumerate(clips)]
    >>> cfg, base = presets.preset("color", n_particles=8, grid=6, chunk=4)
    >>> starts = descent.random_starts(0, base, ["lam"], 2)
    >>> res = cv.cross_validate_search(jax.random.key(0), cfg, base, ["lam"], seqs, starts, k=2, steps=1,
    ...                                final=False, load_frames=lambda s: clips[int(s.name[1])].frames,
    ...                                block=2)  # doctest: +SKIP
    >>> [len(f) for f in res.cv.folds], res.final is None  # doctest: +SKIP
    ([1, 1], True)

(The example compiles the gradient program, tens of seconds on a laptop CPU,
so the doctest run skips it; ``tests/test_tune.py`` runs the same.)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams, stack_params
from jaxsal.sweep import CrossValidation, Programs, evaluate_params, folds
from jaxsal.tune.descent import Cost, SearchResult, search

__all__ = ["TuneCV", "cross_validate_search"]


@dataclasses.dataclass
class TuneCV:
    """The outcome of :func:`cross_validate_search`.

    Attributes:
      cv: :class:`~jaxsal.sweep.CrossValidation` (``chosen[i]``: index into
        ``searches[i].iterates``; ``final``: into ``final.iterates``, ``-1`` without it).
      searches: each fold's :class:`~jaxsal.tune.descent.SearchResult` (trained without that fold).
      held_out: each fold's ``{sequence: AUC}`` of its chosen iterate.
      final: the search on every sequence, or ``None``.
      cost: all searches' and the held-out scoring's :class:`~jaxsal.tune.descent.Cost`.
      stopped: the first search's early-stop reason (a NaN gradient), or ``None``.
    """

    cv: CrossValidation
    searches: list[SearchResult]
    held_out: list[dict[str, float]]
    final: SearchResult | None
    cost: Cost
    stopped: str | None


def cross_validate_search(
    key: jax.Array,
    config: TrackerConfig,
    base: TrackerParams,
    names: Sequence[str],
    sequences: Sequence,
    starts,
    *,
    k: int | None = None,
    fold_seed: int = 0,
    final: bool = True,
    out: str | Path | None = None,
    programs: Programs | None = None,
    **search_kwargs,
) -> TuneCV:
    """K-fold (or leave-one-sequence-out) gradient search, each fold's choice scored held out.

    Args:
      key, config, base, names, starts: as for :func:`~jaxsal.tune.descent.search`.
      sequences: ``S >= 2`` sequences with ground truth.
      k, fold_seed: the folds (:func:`jaxsal.sweep.folds`; ``k=None``: leave one out).
      final: also search on every sequence (the setting to use).
      out: folder for the store (``out/runs``) and the searches' checkpoints
        (``out/tune/fold-<i>.json``, ``out/tune/all.json``); ``None``: nothing kept.
      programs: compiled programs shared by the searches (default: one new set for all).
      **search_kwargs: passed to :func:`~jaxsal.tune.descent.search` (``steps`` is required).

    Returns:
      :class:`TuneCV`. A search that stops early (NaN gradient) keeps its
      iterates; the folds after it still run so the report is complete.
    """
    seqs = list(sequences)
    names_s = [s.name for s in seqs]
    parts = folds(len(seqs), k, fold_seed)
    programs = Programs() if programs is None else programs
    out = None if out is None else Path(out)
    ck = (lambda name: None) if out is None else (lambda name: out / "tune" / f"{name}.json")
    block = search_kwargs.get("block")
    cost, searches, held, chosen, train, held_mean, per_seq = Cost(), [], [], [], [], [], {}
    for i, test in enumerate(parts):
        train_seqs = [seqs[j] for j in range(len(seqs)) if j not in set(test.tolist())]
        res = search(key, config, base, names, train_seqs, starts, store=out, checkpoint=ck(f"fold-{i}"),
                     programs=programs, **search_kwargs)
        searches.append(res)
        best = res.iterates[res.best]
        test_seqs = [seqs[j] for j in test]
        ev = evaluate_params(key, config, stack_params([best.values], base), test_seqs, store=out,
                             load_frames=search_kwargs.get("load_frames"), mesh=search_kwargs.get("mesh"),
                             **({} if block is None else {"block": block}), progress=search_kwargs.get("progress"))
        fold_auc = {s.name: float(ev.auc[0, j]) for j, s in enumerate(test_seqs)}
        cost.gradient_frames += res.cost.gradient_frames
        cost.forward_frames += res.cost.forward_frames + sum(int(s.num_frames) - 1 for s in test_seqs)
        held.append(fold_auc)
        chosen.append(res.best)
        train.append(best.mean_auc)
        held_mean.append(float(np.mean(list(fold_auc.values()))))
        per_seq.update(fold_auc)
    fin = None
    if final:
        fin = search(key, config, base, names, seqs, starts, store=out, checkpoint=ck("all"), programs=programs,
                     **search_kwargs)
        cost.gradient_frames += fin.cost.gradient_frames
        cost.forward_frames += fin.cost.forward_frames
    cv = CrossValidation(
        folds=[[names_s[j] for j in f] for f in parts], chosen=chosen, train=train, held_out=held_mean,
        per_sequence={n: per_seq[n] for n in names_s}, score=float(np.mean(list(per_seq.values()))),
        fold_mean=float(np.mean(held_mean)), final=-1 if fin is None else fin.best,
        final_score=math.nan if fin is None else fin.iterates[fin.best].mean_auc,
    )
    stopped = next((r.stopped for r in [*searches, *([fin] if fin else [])] if r.stopped), None)
    return TuneCV(cv, searches, held, fin, cost, stopped)
