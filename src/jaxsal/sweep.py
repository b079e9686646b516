"""Evaluation sweeps: ``P`` tracker configurations over a dataset in compiled batches.

:func:`sweep_sequence` tracks one sequence with a batch of
:class:`~jaxsal.config.TrackerParams` (every leaf of shape ``(P,)``) and
:func:`evaluate_params` does it for every sequence of a dataset and scores the
result with the OTB rules (:mod:`jaxsal.metrics`). Per sequence and per
``config.chunk`` frames:

* the frame-only features (the HSI bin map, the colour / intensity / motion
  saliency maps of eqs. 6-8) are computed **once**, whatever ``P``: they depend
  on the parameters only through ``pft_sigma``, so configurations are grouped
  by ``pft_sigma`` and each group shares one feature pass;
* one compiled call advances a batch of ``B`` configurations through those
  frames (``vmap`` over configurations, ``lax.scan`` over frames).

Scale out is JAX's own: the configuration axis is sharded over a
:class:`jax.sharding.Mesh` (default: every device of every process, axis name
``"config"``) with :class:`~jax.sharding.NamedSharding` and
:func:`jax.shard_map`, the features are replicated. One GPU, several CPU
devices (``XLA_FLAGS=--xla_force_host_platform_device_count=4``) and several
hosts (after :func:`jax.distributed.initialize`) run the same code; a batch is
padded to a multiple of the device count with copies of its first row, whose
results are dropped. Configurations never interact, so no collective runs
inside the step; boxes are gathered to every process at the end of a chunk
(:func:`jax.experimental.multihost_utils.process_allgather`).

Compilations: one set (features, init, step) per distinct ``(frame size,
batch size, config)``. Frames are not padded to a common size: a padded frame
would change the spectral saliency maps (the PFT of a padded image is not the
image's), so the tracker's output would depend on the bucket. Every batch of a
sweep is padded to the same ``B``, so a dataset with ``k`` frame sizes
compiles ``4 k`` programs (first-frame features, init, chunk features,
steps), timed apart from the run (ahead-of-time
``lower().compile()``), and JAX's persistent compilation cache (when enabled,
as the ``jaxsal`` command does) turns them into cache loads on a second run.

Resuming (with ``store``): results of a (configuration, sequence) pair are
written atomically as JSON under ``store/runs/<sequence>/<id>.json`` when the
sequence finishes (a kill loses at most the sequence in progress); a later
call skips every batch whose results are all there. Batches are cut from the
full configuration list, never from what is left, so a resumed run computes
every batch exactly as an uninterrupted one (same rows, same padding, same
numbers). A stored result is reused only if it was made for the same id
(config, parameters, key), the same ground truth and the same batching
(batch size, device count, JAX and jaxsal versions: they move results by
float round-off); otherwise it is computed again. Configurations with the
same id run once.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxsal import metrics
from jaxsal.config import TrackerConfig, TrackerParams, cxcywh_to_xywh, xywh_to_cxcywh
from jaxsal.saliency import downsample, working_factor
from jaxsal.tracker import (
    _check_params,
    _features_batch,
    _frame_keys,
    _init_core,
    _pad_chunk,
    _step_core,
    check_box,
)

__all__ = [
    "AXIS",
    "SweepResult",
    "SweepStats",
    "config_id",
    "config_mesh",
    "evaluate_params",
    "stack_params",
    "sweep_sequence",
    "table",
    "write_tables",
]

AXIS = "config"

# --------------------------------------------------------------------------- compile bookkeeping

_cache_events = {"hits": 0, "misses": 0}


def _on_event(event: str, **_):
    if event == "/jax/compilation_cache/cache_hits":
        _cache_events["hits"] += 1
    elif event == "/jax/compilation_cache/cache_misses":
        _cache_events["misses"] += 1


jax.monitoring.register_event_listener(_on_event)


@dataclasses.dataclass
class SweepStats:
    """Where a sweep's time went.

    Attributes:
      compile_seconds: ahead-of-time lowering + compiling (or loading from the
        persistent cache) of the sweep's programs.
      run_seconds: everything else inside the sweep (load, features, steps, metrics).
      load_seconds: decoding frames (part of ``run_seconds``).
      programs: programs built this call; ``cache_hits`` of them came from JAX's
        persistent compilation cache (0 when it is off).
      config_frames: configuration-frames tracked (padding rows excluded).
      duplicates: configurations identical to an earlier one (same id), run once.
    """

    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    load_seconds: float = 0.0
    programs: int = 0
    cache_hits: int = 0
    cache_misses: int = 0
    config_frames: int = 0
    duplicates: int = 0

    def as_dict(self) -> dict:
        """The fields as a JSON-ready dict."""
        return dataclasses.asdict(self)


_PROGRAMS: dict = {}


def _program(name, key, build, args, stats: SweepStats | None):
    """The compiled program ``name`` for ``key``, built ahead of time from ``args`` and timed."""
    full = (name, *key)
    prog = _PROGRAMS.get(full)
    if prog is None:
        hits, misses = _cache_events["hits"], _cache_events["misses"]
        t0 = time.perf_counter()
        prog = build().lower(*args).compile()
        if stats is not None:
            stats.compile_seconds += time.perf_counter() - t0
            stats.programs += 1
            stats.cache_hits += _cache_events["hits"] - hits
            stats.cache_misses += _cache_events["misses"] - misses
        _PROGRAMS[full] = prog
    return prog


# --------------------------------------------------------------------------- mesh and placement


def config_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D :class:`~jax.sharding.Mesh` named ``"config"`` over ``devices``
    (default: every device of every process, i.e. ``jax.devices()``)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("config_mesh needs at least one device")
    return Mesh(np.asarray(devs, dtype=object), (AXIS,))


def _put(x: np.ndarray, sharding: NamedSharding) -> jax.Array:
    """A global array from a host array every process holds in full."""
    x = np.asarray(x)
    if sharding.is_fully_addressable:
        return jax.device_put(x, sharding)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def _fetch(x: jax.Array) -> np.ndarray:
    """The whole of a (possibly multi-process) array, on every process."""
    if getattr(x, "is_fully_addressable", True):
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


# --------------------------------------------------------------------------- programs


def _first_features(config: TrackerConfig, frame_hw, pft_sigma, frame, next_frame):
    prev = None
    if next_frame is not None:  # |I_1 - I_0| is frame 0's motion, as tracker.init does
        k = working_factor(frame_hw[0], frame_hw[1], config.long_side)
        prev = jnp.mean(downsample(next_frame, k), axis=-1)
    feats = _features_batch(config, pft_sigma, frame[None], prev)
    return jax.tree_util.tree_map(lambda a: a[0], feats)


def _init_batch(config: TrackerConfig, frame_hw, mesh, params, feats, box_c, key_data):
    def local(p, f, b, kd):
        k = jax.random.wrap_key_data(kd)
        return jax.vmap(lambda q: _init_core(k, config, q, f, b, frame_hw))(p)

    return jax.shard_map(local, mesh=mesh, in_specs=(P(AXIS), P(), P(), P()), out_specs=P(AXIS))(params, feats, box_c, key_data)


def _chunk_features(config: TrackerConfig, pft_sigma, frames, prev_intensity):
    feats = _features_batch(config, pft_sigma, frames, prev_intensity)
    return feats, feats.intensity[-1]  # the next chunk's motion reference (padding repeats the last frame)


def _steps_batch(config: TrackerConfig, frame_hw, mesh, params, states, feats, key_data, valid):
    def one(p, s, f, k, ok):
        def body(carry, inp):
            kk, ff, okk = inp
            s2, info = _step_core(kk, config, p, carry, ff, frame_hw)
            s2 = jax.tree_util.tree_map(lambda a, b: jnp.where(okk, a, b), s2, carry)
            return s2, info.box

        return lax.scan(body, s, (k, f, ok))

    def local(p, s, f, kd, ok):
        k = jax.random.wrap_key_data(kd)
        return jax.vmap(one, in_axes=(0, 0, None, None, None))(p, s, f, k, ok)

    spec = (P(AXIS), P(AXIS), P(), P(), P())
    return jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=(P(AXIS), P(AXIS)))(params, states, feats, key_data, valid)


# --------------------------------------------------------------------------- one sequence


def stack_params(rows: Sequence[TrackerParams | Mapping[str, float]]) -> TrackerParams:
    """A batch ``TrackerParams`` (leaves ``(P,)`` float32) from ``P`` scalar settings
    (each a ``TrackerParams`` or a mapping of overrides of the defaults)."""
    if not rows:
        raise ValueError("stack_params needs at least one setting")
    full = [r if isinstance(r, TrackerParams) else TrackerParams()._replace(**dict(r)) for r in rows]
    return TrackerParams(*(np.asarray([float(r[i]) for r in full], np.float32) for i in range(len(TrackerParams._fields))))


def _rows(params: TrackerParams) -> int:
    params = _check_params(params)
    sizes = {np.shape(v) for v in params}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ValueError(f"a sweep needs every TrackerParams leaf of shape (P,), got shapes {sorted(sizes)}")
    return next(iter(sizes))[0]


def _round_up(n: int, k: int) -> int:
    return -(-n // k) * k


def _pad_rows(params: TrackerParams, idx: np.ndarray, size: int) -> TrackerParams:
    """Rows ``idx`` of ``params`` padded to ``size`` rows with copies of the first."""
    full = np.concatenate([idx, np.full(size - len(idx), idx[0])])
    return TrackerParams(*(np.asarray(v, np.float32)[full] for v in params))


def _batches(params: TrackerParams, batch: int) -> list[np.ndarray]:
    """Row indices of each batch: grouped by ``pft_sigma`` (first-appearance order), cut in order."""
    pft = np.asarray(params.pft_sigma, np.float32)
    out = []
    for value in dict.fromkeys(pft.tolist()):
        rows = np.flatnonzero(pft == np.float32(value))
        out += [rows[i : i + batch] for i in range(0, len(rows), batch)]
    return out


def _batch_size(params: TrackerParams, batch: int | None, n_dev: int) -> int:
    """Every batch's padded size: ``min(batch, largest pft_sigma group)`` up to a multiple of the devices."""
    pft = np.asarray(params.pft_sigma, np.float32)
    largest = max(int(np.sum(pft == v)) for v in np.unique(pft))
    b = largest if batch is None else min(batch, largest)
    return _round_up(max(b, 1), n_dev)


def sweep_sequence(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: np.ndarray,
    box,
    *,
    mesh: Mesh | None = None,
    batch: int | None = None,
    batches: Sequence[np.ndarray] | None = None,
    batch_size: int | None = None,
    stats: SweepStats | None = None,
    progress: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Track one sequence with ``P`` parameter settings at once.

    Args:
      key: PRNG key, shared by every setting (row ``p`` gets the boxes
        :func:`jaxsal.tracker.track` gives it alone, up to float round-off).
      config: static :class:`TrackerConfig`.
      params: :class:`TrackerParams` whose leaves are ``(P,)``.
      frames: ``(T, H, W, 3)`` RGB (NumPy, ``uint8`` or float in ``[0, 1]``).
      box: OTB ``(x, y, w, h)`` of the target in frame 0.
      mesh: devices to shard the configurations over (default :func:`config_mesh`).
      batch: at most this many configurations per compiled call (default all).
      batches, batch_size: explicit row groups and their padded size (what
        :func:`evaluate_params` passes so that resumed runs batch identically);
        every group must share one ``pft_sigma``.
      stats: accumulates compile and run time.
      progress: called with the number of configuration-frames done after each chunk.

    Returns:
      ``(P, T, 4)`` float64 OTB boxes per setting; ``[:, 0]`` is ``box``.

    Example:
      >>> import jax
      >>> from jaxsal import sweep
      >>> from jaxsal.config import config_for
      >>> from jaxsal.synthetic import synthetic_clip
      >>> clip = synthetic_clip(n_frames=6, height=48, width=64)
      >>> params = sweep.stack_params([{"lam": 10.0}, {"lam": 25.0}, {"sigma_pos": 0.1}])
      >>> cfg = config_for("color", n_particles=16, chunk=4)
      >>> sweep.sweep_sequence(jax.random.key(0), cfg, params, clip.frames, clip.boxes[0]).shape
      (3, 6, 4)
    """
    frames = np.asarray(frames) if not isinstance(frames, np.ndarray) else frames
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] < 1:
        raise ValueError(f"frames must have shape (T, H, W, 3) (RGB), got {tuple(frames.shape)}")
    if frames.dtype != np.uint8 and not np.issubdtype(frames.dtype, np.floating):
        raise TypeError(f"frames must be uint8 or float in [0, 1], got {frames.dtype}")
    n_rows = _rows(params)
    mesh = config_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    if batches is None:
        batches = _batches(params, n_rows if batch is None else batch)
        batch_size = _batch_size(params, batch, n_dev)
    elif batch_size is None or batch_size % n_dev or any(len(b) > batch_size for b in batches):
        raise ValueError(f"batch_size {batch_size} must hold every batch and be a multiple of the {n_dev} devices")
    t_total, height, width = frames.shape[:3]
    frame_hw = (height, width)
    box_c = np.asarray(xywh_to_cxcywh(check_box(box, height, width)), np.float32)
    key_data = np.asarray(jax.random.key_data(_frame_keys(key, t_total)))
    rep = NamedSharding(mesh, P())
    shard = NamedSharding(mesh, P(AXIS))
    shape_key = (config, frame_hw, str(frames.dtype), batch_size, mesh)
    c = config.chunk
    out = np.full((n_rows, t_total, 4), np.nan)
    out[:, 0] = np.asarray(cxcywh_to_xywh(box_c), np.float64)

    pft_values = np.asarray(params.pft_sigma, np.float32)
    groups: dict[float, list[np.ndarray]] = {}
    for rows in batches:
        rows = np.asarray(rows)
        value = float(pft_values[rows[0]])
        if np.any(pft_values[rows] != np.float32(value)):
            raise ValueError("every batch must share one pft_sigma")
        groups.setdefault(value, []).append(rows)

    first = _put(frames[0], rep)
    nxt = _put(frames[1], rep) if t_total > 1 else None
    for value, group in groups.items():
        pft = _put(np.float32(value), rep)
        args = (pft, first, nxt)
        fprog = _program("first", (*shape_key, t_total > 1), lambda: jax.jit(
            functools.partial(_first_features, config, frame_hw), out_shardings=rep), args, stats)
        feats0 = fprog(*args)
        bc, kd0 = _put(box_c, rep), _put(key_data[0], rep)
        states = []
        for rows in group:
            prm = jax.tree_util.tree_map(lambda a: _put(a, shard), _pad_rows(params, rows, batch_size))
            args = (prm, feats0, bc, kd0)
            iprog = _program("init", shape_key, lambda: jax.jit(
                functools.partial(_init_batch, config, frame_hw, mesh), out_shardings=shard), args, stats)
            states.append((prm, iprog(*args)))
        prev = feats0.intensity
        for start in range(1, t_total, c):
            stop = min(start + c, t_total)
            n = stop - start
            chunk, kd, valid = _pad_chunk(frames[start:stop], key_data[start:stop], c)
            args = (pft, _put(chunk, rep), prev)
            cprog = _program("features", shape_key, lambda: jax.jit(
                functools.partial(_chunk_features, config), out_shardings=rep), args, stats)
            feats, prev = cprog(*args)
            kd_g, valid_g = _put(kd, rep), _put(valid, rep)
            for i, (prm, st) in enumerate(states):
                args = (prm, st, feats, kd_g, valid_g)
                sprog = _program("steps", shape_key, lambda: jax.jit(
                    functools.partial(_steps_batch, config, frame_hw, mesh), out_shardings=(shard, shard)), args, stats)
                st, boxes = sprog(*args)
                states[i] = (prm, st)
                rows = group[i]
                out[rows, start:stop] = _fetch(boxes)[: len(rows), :n]
                if progress is not None:
                    progress(len(rows) * n)
            if stats is not None:
                stats.config_frames += sum(len(r) for r in group) * n
    return out


# --------------------------------------------------------------------------- a dataset


@dataclasses.dataclass
class SweepResult:
    """Per-configuration, per-sequence scores of :func:`evaluate_params`.

    Attributes:
      sequences: the ``S`` sequence names.
      auc, precision_20, success_50: ``(P, S)`` OTB scores.
      iou: with ``per_frame=True``, ``iou[p][s]`` is the ``(T,)`` per-frame
        overlap (OTB toolkit rules; NaN where the ground truth is invalid).
      ids: the ``P`` configuration ids (see :func:`config_id`).
      stats: :class:`SweepStats`.
    """

    sequences: list[str]
    auc: np.ndarray
    precision_20: np.ndarray
    success_50: np.ndarray
    ids: list[str]
    iou: list[list[np.ndarray]] | None
    stats: SweepStats

    def mean(self, metric: str = "auc") -> np.ndarray:
        """``(P,)`` mean over sequences of ``metric`` (``auc``, ``precision_20`` or ``success_50``)."""
        return np.mean(getattr(self, metric), axis=1)


def config_id(config: TrackerConfig, params_row: Mapping[str, float], key: jax.Array) -> str:
    """A stable 16-hex id of one (config, parameter setting, key): the results file name."""
    blob = json.dumps({
        "config": dataclasses.asdict(config),
        "params": {k: float(np.float32(v)).hex() for k, v in params_row.items()},
        "key": np.asarray(jax.random.key_data(key)).tolist(),
    }, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _folder(name: str) -> str:
    """A file-system-safe folder name per sequence; names that had to change get a hash (no collisions)."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", name)
    return safe if safe == name else f"{safe}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def _run_tag(seq, batch_size: int, n_dev: int) -> dict:
    """What a stored result depends on besides its configuration id: the sequence's
    ground truth and the batching (which moves results by float round-off)."""
    from jaxsal import __version__

    gt = np.ascontiguousarray(np.asarray(seq.groundtruth, np.float64))
    box = np.ascontiguousarray(np.asarray(seq.init_box, np.float64))
    return {"sequence": seq.name, "num_frames": int(seq.num_frames),
            "groundtruth_sha1": hashlib.sha1(gt.tobytes() + box.tobytes()).hexdigest(),
            "batch_size": int(batch_size), "devices": int(n_dev), "jax": jax.__version__, "jaxsal": __version__}


def _row(params: TrackerParams, p: int) -> dict[str, float]:
    return {k: float(np.asarray(v)[p]) for k, v in zip(TrackerParams._fields, params)}


def _score(boxes: np.ndarray, gt: np.ndarray, per_frame: bool) -> dict:
    ev = metrics.evaluate(boxes, gt)
    out = {k: ev[k] for k in ("auc", "precision_20", "success_50", "mean_iou", "n_frames")}
    if per_frame:
        e = metrics.toolkit_frame_errors(boxes, gt)
        out["iou"] = [None if not ok else float(v) for v, ok in zip(e["overlap"], e["valid"])]
    return out


def _load_done(path: Path, cid: str, tag: dict, per_frame: bool) -> dict | None:
    """A stored result if it is complete and was made for this id, sequence and batching; else ``None``."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent or damaged: run again
    if not isinstance(rec, dict) or rec.get("config") != cid or rec.get("run") != tag:
        return None
    if not all(isinstance(rec.get(k), (int, float)) for k in ("auc", "precision_20", "success_50")):
        return None
    if per_frame and not (isinstance(rec.get("iou"), list) and len(rec["iou"]) == tag["num_frames"]):
        return None
    return rec


def evaluate_params(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    sequences: Sequence,
    *,
    mesh: Mesh | None = None,
    batch: int | None = 64,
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
      config: static :class:`TrackerConfig`.
      params: :class:`TrackerParams` with ``(P,)`` leaves (:func:`stack_params`).
      sequences: :class:`jaxsal.datasets.Sequence` objects with ground truth.
      mesh: devices for the configuration axis (default :func:`config_mesh`).
      batch: configurations per compiled call (``None``: all of a ``pft_sigma`` group).
      per_frame: also return (and store) per-frame IoU.
      store: folder for resumable results (written by process 0 only, whose
        view of it decides what is skipped; on other processes rows read from
        it are NaN unless it is a shared file system); ``None``: keep nothing.
      load_frames: ``seq -> (T, H, W, 3) uint8`` (default :func:`jaxsal.datasets.load_frames`).
      progress: called with configuration-frames done, after each chunk.
      on_sequence: called with each sequence's name before it runs.
      on_plan: called once, before any work, with the configuration-frames
        to run and those already in ``store`` (for a progress bar's total).

    Returns:
      :class:`SweepResult`.
    """
    from jaxsal import datasets

    t_start = time.perf_counter()
    stats = SweepStats()
    n_all = _rows(params)
    mesh = config_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    load = datasets.load_frames if load_frames is None else load_frames
    seqs = list(sequences)
    for s in seqs:
        if s.groundtruth is None:
            raise datasets.DataError(f"{s.name}: a sweep needs ground truth")
    all_ids = [config_id(config, _row(params, p), key) for p in range(n_all)]
    first: dict[str, int] = {}
    for p, cid in enumerate(all_ids):
        first.setdefault(cid, p)
    uniq = np.asarray(list(first.values()))  # duplicates (same id) run once
    stats.duplicates = n_all - len(uniq)
    params = TrackerParams(*(np.asarray(v, np.float32)[uniq] for v in params))
    ids = [all_ids[p] for p in uniq]
    n_rows = len(uniq)
    batches = _batches(params, n_rows if batch is None else batch)
    batch_size = _batch_size(params, batch, n_dev)
    multi = jax.process_count() > 1
    if multi:  # every process must see the same work, or the collectives would not match
        from jax.experimental import multihost_utils

        view = hashlib.sha1(json.dumps([ids, [(s.name, int(s.num_frames)) for s in seqs]]).encode()).digest()
        multihost_utils.assert_equal(np.frombuffer(view, np.uint8), "the processes see different sweeps or datasets")
    writer = store is not None and jax.process_index() == 0
    root = Path(store) if store is not None else None
    n_seq = len(seqs)
    tags = [_run_tag(s, batch_size, n_dev) for s in seqs]
    auc, prec, succ = (np.full((n_rows, n_seq), np.nan) for _ in range(3))
    iou = [[None] * n_seq for _ in range(n_rows)] if per_frame else None
    stored: list[dict[int, dict]] = []
    done = np.zeros((n_seq, n_rows), bool)
    for si, seq in enumerate(seqs):  # what an earlier run finished
        recs: dict[int, dict] = {}
        if root is not None:
            folder = root / "runs" / _folder(seq.name)
            for p, cid in enumerate(ids):
                rec = _load_done(folder / f"{cid}.json", cid, tags[si], per_frame)
                if rec is not None:
                    recs[p] = rec
        stored.append(recs)
        done[si, list(recs)] = True
    if multi:  # process 0's store decides; every process skips the same batches
        done = np.asarray(multihost_utils.broadcast_one_to_all(done))
    todos = [[b for b in batches if not done[si, b].all()] for si in range(n_seq)]
    if on_plan is not None:
        steps = [max(s.num_frames - 1, 0) for s in seqs]
        todo_cf = sum(len(np.concatenate(t)) * n for t, n in zip(todos, steps) if t)
        on_plan(todo_cf, n_rows * sum(steps) - todo_cf)
    for si in range(n_seq):  # programs are kept per frame size: each size compiles once per process
        seq, recs, todo = seqs[si], stored[si], todos[si]
        if todo:
            if on_sequence is not None:
                on_sequence(seq.name)
            t0 = time.perf_counter()
            frames = load(seq)
            stats.load_seconds += time.perf_counter() - t0
            try:
                check_box(seq.init_box, *np.shape(frames)[1:3])
            except ValueError as exc:
                raise datasets.DataError(f"{seq.name}: initial {exc}") from None
            run = np.concatenate(todo)  # only the rows still to run are tracked (and held in memory)
            pos = {int(p): i for i, p in enumerate(run)}
            sub = TrackerParams(*(v[run] for v in params))
            boxes = sweep_sequence(key, config, sub, frames, seq.init_box, mesh=mesh,
                                   batches=[np.asarray([pos[int(p)] for p in b]) for b in todo],
                                   batch_size=batch_size, stats=stats, progress=progress)
            for i, p in enumerate(run):
                rec = {"config": ids[p], "sequence": seq.name, "run": tags[si], **_score(boxes[i], seq.groundtruth, per_frame)}
                recs[int(p)] = rec
                if writer:
                    metrics.atomic_write_text(root / "runs" / _folder(seq.name) / f"{ids[p]}.json", json.dumps(rec))
            del boxes
        for p, rec in recs.items():
            auc[p, si], prec[p, si], succ[p, si] = rec["auc"], rec["precision_20"], rec["success_50"]
            if per_frame:
                iou[p][si] = np.asarray([np.nan if v is None else v for v in rec["iou"]], np.float64)
    stats.run_seconds = time.perf_counter() - t_start - stats.compile_seconds
    back = np.asarray([int(np.flatnonzero(uniq == first[cid])[0]) for cid in all_ids])  # duplicates share a row
    return SweepResult([s.name for s in seqs], auc[back], prec[back], succ[back], all_ids,
                       None if iou is None else [iou[b] for b in back], stats)


# --------------------------------------------------------------------------- tables


def table(result: SweepResult, configs: Sequence[Mapping[str, float]], *, metric: str = "auc") -> list[dict]:
    """One row per configuration, best first: its index, id, swept values, mean
    AUC / P@20 / success@0.5 over the sequences and the per-sequence ``metric``."""
    if metric not in ("auc", "precision_20", "success_50"):
        raise ValueError(f"metric must be auc, precision_20 or success_50, got {metric!r}")
    rows = []
    for p, cfg in enumerate(configs):
        row = {"rank": 0, "config": p, "id": result.ids[p], **{k: float(v) for k, v in cfg.items()},
               "mean_auc": float(np.mean(result.auc[p])), "mean_precision_20": float(np.mean(result.precision_20[p])),
               "mean_success_50": float(np.mean(result.success_50[p]))}
        row.update({f"{metric}:{name}": float(getattr(result, metric)[p, s]) for s, name in enumerate(result.sequences)})
        rows.append(row)
    rows.sort(key=lambda r: (-r[f"mean_{metric}"], r["config"]))
    for i, r in enumerate(rows):
        r["rank"] = i + 1
    return rows


def write_tables(out: str | Path, rows: Sequence[Mapping], extra: Mapping) -> tuple[Path, Path]:
    """Write ``rows`` (from :func:`table`) as ``out/results.csv`` and, with
    ``extra`` (the sweep's settings, skipped configurations, timings) and the
    best row, ``out/results.json``; both atomically."""
    import csv
    import io

    out = Path(out)
    buf = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    csv_path = metrics.atomic_write_text(out / "results.csv", buf.getvalue())
    doc = {**extra, "best": rows[0] if rows else None, "configurations": list(rows)}
    json_path = metrics.write_report(out / "results.json", doc)
    return csv_path, json_path
