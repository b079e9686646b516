"""``P`` settings over a dataset, scored with the OTB rules, resumable: :func:`evaluate_params`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np
from jax.sharding import Mesh

from jaxsal import metrics
from jaxsal.config import TrackerConfig
from jaxsal.io import DataError
from jaxsal.params import TrackerParams, check_params
from jaxsal.sweep.engine import DEFAULT_BLOCK, plan, sweep_sequence
from jaxsal.sweep.mesh import agree, all_equal, config_mesh
from jaxsal.sweep.programs import Programs, SweepStats
from jaxsal.sweep.store import Store, config_id, run_tag
from jaxsal.tracker import check_box

__all__ = ["SweepResult", "evaluate_params", "row"]


@dataclasses.dataclass
class SweepResult:
    """Per-configuration, per-sequence scores of :func:`evaluate_params`.

    Attributes:
      sequences: the ``S`` sequence names.
      auc, precision_20, success_50: ``(P, S)`` OTB scores.
      ids: the ``P`` configuration ids (see :func:`~jaxsal.sweep.store.config_id`).
      iou: with ``per_frame=True``, ``iou[p][s]`` is the ``(T,)`` per-frame
        overlap (OTB toolkit rules; NaN where the ground truth is invalid).
      stats: :class:`~jaxsal.sweep.programs.SweepStats`.
    """

    sequences: list[str]
    auc: np.ndarray
    precision_20: np.ndarray
    success_50: np.ndarray
    ids: list[str]
    iou: list[list[np.ndarray]] | None
    stats: SweepStats

    def mean(self, metric: str = "auc", sequences: Sequence[int] | None = None) -> np.ndarray:
        """``(P,)`` mean of ``metric`` (``auc``, ``precision_20`` or ``success_50``)
        over all sequences, or over the sequence indices ``sequences``."""
        values = getattr(self, metric)
        return np.mean(values if sequences is None else values[:, list(sequences)], axis=1)


def row(params: TrackerParams, p: int) -> dict[str, float]:
    """Setting ``p`` of a batch as ``{field: value}``."""
    return {k: float(np.asarray(v)[p]) for k, v in zip(TrackerParams._fields, params)}


def _score(boxes: np.ndarray, gt: np.ndarray, per_frame: bool) -> dict:
    ev = metrics.evaluate(boxes, gt)
    out = {k: ev[k] for k in ("auc", "precision_20", "success_50", "mean_iou", "n_frames")}
    if per_frame:
        e = metrics.toolkit_frame_errors(boxes, gt)
        out["iou"] = [None if not ok else float(v) for v, ok in zip(e["overlap"], e["valid"])]
    return out


def evaluate_params(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    sequences: Sequence,
    *,
    mesh: Mesh | None = None,
    block: int = DEFAULT_BLOCK,
    per_frame: bool = False,
    store: str | Path | None = None,
    load_frames: Callable | None = None,
    progress: Callable[[int], None] | None = None,
    on_sequence: Callable[[str], None] | None = None,
    on_plan: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Evaluate ``P`` parameter settings on every sequence (OTB one-pass evaluation).

    Args:
      key: PRNG key; every setting and every sequence starts from it (as
        ``jaxsal eval --seed`` does, so a row of defaults scores what ``eval``
        does, up to float round-off that a particle filter can amplify).
      config: static :class:`~jaxsal.config.TrackerConfig`.
      params: :class:`~jaxsal.params.TrackerParams` with ``(P,)`` leaves (:func:`~jaxsal.params.stack_params`).
      sequences: :class:`jaxsal.datasets.Sequence` objects with ground truth.
      mesh: devices for the configuration axis (default: all of them).
      block: settings per device per compiled call (results depend on it by
        float round-off only; not on the number of devices).
      per_frame: also return (and store) per-frame IoU.
      store: folder for resumable results (written by process 0 only, whose
        view of it decides what is skipped); ``None``: keep nothing.
      load_frames: ``seq -> (T, H, W, 3) uint8`` (default :func:`jaxsal.datasets.load_frames`).
      progress: called with configuration-frames done, after each chunk.
      on_sequence: called with each sequence's name before it runs.
      on_plan: called once, before any work, with the configuration-frames
        to run and those already in ``store`` (for a progress bar's total).

    Returns:
      :class:`SweepResult`.

    Raises:
      DataError: a sequence without ground truth, a bad start box or frame (on
        every process of a multi-process sweep, promptly, naming the process).
    """
    from jaxsal import datasets

    t_start = time.perf_counter()
    stats = SweepStats()
    programs = Programs(stats)
    params = TrackerParams(*(np.asarray(v, np.float32) for v in check_params(params, batched=True)))
    n_all = params.lam.shape[0]
    mesh = config_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    load = datasets.load_frames if load_frames is None else load_frames
    seqs = list(sequences)
    for s in seqs:
        if s.groundtruth is None:
            raise DataError(f"{s.name}: a sweep needs ground truth")
    all_ids = [config_id(config, row(params, p), key) for p in range(n_all)]
    first: dict[str, int] = {}
    for p, cid in enumerate(all_ids):
        first.setdefault(cid, p)
    uniq = np.asarray(list(first.values()))  # duplicates (same id) run once
    stats.duplicates = n_all - len(uniq)
    params = TrackerParams(*(v[uniq] for v in params))
    ids = [all_ids[p] for p in uniq]
    n_rows = len(uniq)
    calls = plan(params, block, n_dev)
    view = hashlib.sha1(json.dumps([ids, [(s.name, int(s.num_frames)) for s in seqs]]).encode()).digest()
    all_equal(view, "the processes see different sweeps or datasets")
    box_store = Store(store, writer=jax.process_index() == 0)
    n_seq = len(seqs)
    tags = [run_tag(s, block) for s in seqs]
    auc, prec, succ = (np.full((n_rows, n_seq), np.nan) for _ in range(3))
    iou = [[None] * n_seq for _ in range(n_rows)] if per_frame else None
    stored: list[dict[int, dict]] = []
    done = np.zeros((n_seq, n_rows), bool)
    for si, seq in enumerate(seqs):  # what an earlier run finished
        recs = {p: rec for p, cid in enumerate(ids) if (rec := box_store.load(seq.name, cid, tags[si], per_frame)) is not None}
        stored.append(recs)
        done[si, list(recs)] = True
    if jax.process_count() > 1:  # process 0's store decides; every process skips the same calls
        from jax.experimental import multihost_utils

        done = np.asarray(multihost_utils.broadcast_one_to_all(done))
    todos = [[c for c in calls if not done[si, c].all()] for si in range(n_seq)]
    if on_plan is not None:
        steps = [max(s.num_frames - 1, 0) for s in seqs]
        todo_cf = sum(len(np.concatenate(t)) * n for t, n in zip(todos, steps) if t)
        on_plan(todo_cf, n_rows * sum(steps) - todo_cf)
    for si in range(n_seq):
        seq, recs, todo = seqs[si], stored[si], todos[si]
        if todo:
            if on_sequence is not None:
                on_sequence(seq.name)
            t0 = time.perf_counter()
            frames, error = None, None
            try:
                frames = load(seq)
                check_box(seq.init_box, *np.shape(frames)[1:3])
            except ValueError as exc:  # DataError included
                error = DataError(f"{seq.name}: initial {exc}" if frames is not None else str(exc))
            agree(error, DataError)  # every process stops together, with one message
            stats.load_seconds += time.perf_counter() - t0
            run = np.concatenate(todo)  # only the rows still to run are tracked (and held in memory)
            pos = {int(p): i for i, p in enumerate(run)}
            sub = TrackerParams(*(v[run] for v in params))
            boxes = sweep_sequence(key, config, sub, frames, seq.init_box, mesh=mesh, block=block,
                                   calls=[np.asarray([pos[int(p)] for p in c]) for c in todo],
                                   programs=programs, progress=progress)
            for i, p in enumerate(run):
                rec = {"config": ids[p], "sequence": seq.name, "run": tags[si], **_score(boxes[i], seq.groundtruth, per_frame)}
                recs[int(p)] = rec
                box_store.save(seq.name, rec)
            del boxes, frames
        for p, rec in recs.items():
            auc[p, si], prec[p, si], succ[p, si] = rec["auc"], rec["precision_20"], rec["success_50"]
            if per_frame:
                iou[p][si] = np.asarray([np.nan if v is None else v for v in rec["iou"]], np.float64)
    stats.run_seconds = time.perf_counter() - t_start - stats.compile_seconds
    back = np.asarray([int(np.flatnonzero(uniq == first[cid])[0]) for cid in all_ids])  # duplicates share a row
    return SweepResult([s.name for s in seqs], auc[back], prec[back], succ[back], all_ids,
                       None if iou is None else [iou[b] for b in back], stats)
