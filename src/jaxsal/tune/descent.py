"""Gradient search: optax over ``S`` vmapped starts, minibatches of sequences, the best iterate by true OTB AUC.

:func:`search` optimises the unconstrained coordinates ``u`` (:mod:`~jaxsal.tune.transforms`)
of a few :class:`~jaxsal.params.TrackerParams` fields from ``S`` starting
points at once. Each step:

1. draws a minibatch of the sequences (seeded by ``(seed, step)``; all of them
   by default);
2. runs, sequence after sequence, one compiled call that tracks the sequence
   from every start (``vmap`` over starts, the starts sharded over the
   ``"config"`` device mesh of :mod:`jaxsal.sweep.mesh`, frame features
   computed once and kept) and returns the surrogate loss
   (:mod:`~jaxsal.tune.loss`) and its gradient; the minibatch gradient is the
   mean over its sequences;
3. stops, keeping what it found, if a gradient is NaN or infinite (naming the
   step, parameter, start and sequence), else applies one optax update
   (default ``optax.adam(learning_rate)``) to all starts.

The surrogate only guides: every ``eval_every`` steps and at the end the
iterates are scored by the **true** OTB AUC on all the search's sequences,
with :func:`jaxsal.sweep.evaluate_params` (the sweep's programs, resumable
store and results), and the best iterate is the one with the highest mean
AUC (the surrogate's best is never trusted). When the minibatch is every
sequence, step ``k``'s own forward pass is a complete run of the tracker at
iterate ``k`` (the same boxes as :func:`jaxsal.tracker.track`), so iterates
are scored from it at no cost and written to the same store
(``score_from_gradient``, on by default).

With ``screen_top=S``, ``starts`` is a pool of ``K >= S`` candidate
settings instead: each is first scored by the true AUC on the search's
sequences (a forward sweep; iterates of step ``-1``, source ``"screen"``, each
counted at its own cost in pool order, so a budget cut inside the screen
sees exactly a random search's first draws), and the descent starts from the
``S`` best of them (step 0 is those rows to float32 round-off, so it is not
scored again; with the whole set as minibatch its gradient pass scores it).
A local method in a landscape as rough as a particle filter's spends its
steps better from the best of a few draws than from arbitrary ones
(``experiments/results/tune.md``).

After every step the search state (``u``, the optimiser state, the scores) is
written atomically to ``checkpoint``; a rerun with the same settings resumes
there (and may ask for more steps).

Cost is counted in tracker frames: :attr:`Cost.gradient_frames` (start-frames
through forward and backward) and :attr:`Cost.forward_frames` (configuration-
frames of :func:`~jaxsal.sweep.evaluate_params`); ``experiments/bench_tune.py``
measures what a gradient frame costs in forward frames.

Example:
    >>> import jax, numpy as np
    >>> from jaxsal import datasets, presets, synthetic
    >>> from jaxsal.tune import descent
    >>> clip = synthetic.synthetic_clip(n_frames=6, height=48, width=64)
    >>> seq = datasets.Sequence("clip", None, None, clip.boxes, (), clip.boxes[0], 6)
    >>> cfg, base = presets.preset("color", n_particles=8, grid=6, chunk=4)
    >>> starts = descent.random_starts(0, base, ["lam", "sigma_pos"], 2)
    >>> res = descent.search(jax.random.key(0), cfg, base, ["lam", "sigma_pos"], [seq], starts, steps=1,
    ...                      load_frames=lambda s: clip.frames, block=2)  # doctest: +SKIP
    >>> [(it.step, it.start) for it in res.iterates]  # doctest: +SKIP
    [(0, 0), (0, 1), (1, 0), (1, 1)]
    >>> sorted(res.best_values())  # doctest: +SKIP
    ['lam', 'sigma_pos']

(The search compiles the gradient program, tens of seconds on a laptop CPU,
so the doctest run skips it; ``tests/test_tune.py`` runs the same.)
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxsal import kernel, metrics
from jaxsal.config import TrackerConfig
from jaxsal.io import DataError, atomic_write_text
from jaxsal.params import TrackerParams, check_params, param_problems, stack_params
from jaxsal.sweep import AXIS, DEFAULT_BLOCK, Programs, Store, SweepStats, config_id, config_mesh, evaluate_params, run_tag
from jaxsal.sweep.mesh import agree, all_equal, fetch, put
from jaxsal.tracker import check_box
from jaxsal.tune import loss as loss_mod
from jaxsal.tune.transforms import decode, encode

__all__ = ["TuneError", "Cost", "Iterate", "SearchResult", "Gradients", "check_names", "random_starts", "first_frames",
           "value_and_grad", "search",
           "LEARNING_RATE", "PAD"]

LEARNING_RATE = 0.05
PAD = 8  # sequences are padded to a multiple of this many frames, so lengths share programs


class TuneError(ValueError):
    """Bad tuning input: an unknown, non-float or unreachable parameter, a bad start (one line)."""


@dataclasses.dataclass
class Cost:
    """Tracker frames a search ran: through forward and backward, and forward only (scoring)."""

    gradient_frames: int = 0
    forward_frames: int = 0

    def total(self, gradient_cost: float) -> float:
        """In forward frames, a gradient frame counted as ``gradient_cost`` forward frames."""
        return self.forward_frames + gradient_cost * self.gradient_frames


@dataclasses.dataclass
class Iterate:
    """One scored iterate: the parameters of start ``start`` after ``step`` updates.

    Attributes:
      step, start: where it is in the search.
      values: ``{name: value}`` of the tuned parameters (float32 values as floats).
      id: its configuration id (:func:`jaxsal.sweep.config_id`), the store's file name.
      auc, precision_20, success_50: ``(S_seq,)`` OTB scores on the search's sequences.
      loss: the surrogate on step ``step``'s minibatch (NaN for the final iterate).
      cost: the search's :class:`Cost` when it was scored (its own scoring included).
      source: ``"gradient"`` (scored from its step's forward pass), ``"evaluate"``,
        or ``"screen"`` (a pool candidate of ``screen_top``; ``step`` -1, ``start`` its pool row).
    """

    step: int
    start: int
    values: dict[str, float]
    id: str
    auc: np.ndarray
    precision_20: np.ndarray
    success_50: np.ndarray
    loss: float
    cost: Cost
    source: str

    @property
    def mean_auc(self) -> float:
        return float(np.mean(self.auc))


@dataclasses.dataclass
class SearchResult:
    """What :func:`search` found.

    Attributes:
      names: the tuned parameters.
      sequences: the names of the sequences searched on.
      iterates: every scored :class:`Iterate`, in order.
      losses: ``(steps_done, S)`` surrogate per step and start (on its minibatch).
      best: index into ``iterates`` of the highest mean AUC (the earliest on ties).
      steps_done: optimiser updates applied.
      stopped: ``None``, or why the search stopped early (a NaN gradient, named).
      cost: the :class:`Cost` of the whole search.
      stats: compile / run time (:class:`~jaxsal.sweep.SweepStats`).
      screened: with ``screen_top``, the pool rows the descent started from (best first); else ``None``.
    """

    names: tuple[str, ...]
    sequences: list[str]
    iterates: list[Iterate]
    losses: np.ndarray
    best: int
    steps_done: int
    stopped: str | None
    cost: Cost
    stats: SweepStats
    screened: list[int] | None = None

    def best_values(self) -> dict[str, float]:
        """``{name: value}`` of the best iterate."""
        return dict(self.iterates[self.best].values)

    def best_until(self, budget: float, gradient_cost: float) -> int | None:
        """Index of the best iterate scored within ``budget`` forward frames (``None``: none was)."""
        ok = [i for i, it in enumerate(self.iterates) if it.cost.total(gradient_cost) <= budget]
        return max(ok, key=lambda i: (self.iterates[i].mean_auc, -i)) if ok else None


# --------------------------------------------------------------------------- inputs


def check_names(config: TrackerConfig, names: Sequence[str]) -> tuple[str, ...]:
    """Validate the names of the parameters to tune for ``config``.

    Raises:
      TuneError: an empty list, a repeated name, a :class:`~jaxsal.config.TrackerConfig`
        field (static: integers and switches that set shapes, not floats), an
        unknown name (with the nearest valid one), or a parameter the gradient
        cannot reach in this config (:func:`jaxsal.tune.loss.unreachable`, with the reason).
    """
    import difflib

    names = tuple(str(n).strip() for n in names)
    if not names or any(not n for n in names):
        raise TuneError("no parameters to tune (give a comma-separated list of TrackerParams fields)")
    seen = [n for i, n in enumerate(names) if n in names[:i]]
    if seen:
        raise TuneError(f"{seen[0]} is named twice")
    static = {f.name for f in dataclasses.fields(TrackerConfig)}
    for n in names:
        if n in static:
            raise TuneError(f"{n} is a TrackerConfig field (static: it sets shapes or switches a cue), "
                            "not a float parameter; only TrackerParams fields can be tuned by gradient")
        if n not in TrackerParams._fields:
            near = difflib.get_close_matches(n, TrackerParams._fields, n=1)
            raise TuneError(f"unknown parameter {n!r}" + (f" (did you mean {near[0]!r}?)" if near else ""))
    bad = loss_mod.unreachable(config, names)
    if bad:
        what = "; ".join(f"{n}: {why}" for n, why in bad.items())
        raise TuneError(f"the gradient cannot reach {', '.join(bad)} with this tracker ({what})")
    return names


def random_starts(seed: int, base: TrackerParams, names: Sequence[str], n: int, *, spread: float = 0.5) -> np.ndarray:
    """``(n, len(names))`` starting values: row 0 is ``base``, the others ``base`` perturbed by
    ``N(0, spread^2)`` in the unconstrained coordinates (``spread = 0.5``: scales times ``e^{+-0.5}``)."""
    if n < 1:
        raise TuneError(f"starts must be >= 1, got {n}")
    x0 = np.asarray([[float(getattr(base, k)) for k in names]], np.float64)
    u0 = encode(names, x0)
    noise = np.random.default_rng(seed).normal(0.0, spread, (n, len(names))).astype(np.float32)
    noise[0] = 0.0
    out = np.asarray(decode(names, u0 + noise), np.float64)
    out[0] = x0[0]
    return out


def first_frames(seq, n: int | None):
    """``seq`` cut to its first ``n`` frames (``None``: as it is), for quick searches on long footage."""
    if n is None or n >= seq.num_frames:
        return seq
    gt = None if seq.groundtruth is None else seq.groundtruth[:n]
    paths = None if seq.frame_paths is None else seq.frame_paths[:n]
    return dataclasses.replace(seq, frame_paths=paths, groundtruth=gt, num_frames=int(n))


def _check_starts(base: TrackerParams, names: tuple[str, ...], starts) -> np.ndarray:
    x = np.asarray(starts, np.float64)
    if x.ndim == 1:
        x = x[None]
    if x.ndim != 2 or x.shape[1] != len(names) or x.shape[0] < 1:
        raise TuneError(f"starts must be (S, {len(names)}) values of {', '.join(names)}, got shape {x.shape}")
    for s, row in enumerate(x):
        problems = param_problems(base._replace(**dict(zip(names, row.tolist()))))
        if problems:
            raise TuneError(f"start {s}: {problems[0]}")
    return x


# --------------------------------------------------------------------------- programs


@functools.lru_cache(maxsize=64)
def _forward(config, frame_hw, names, distance_weight):
    return loss_mod.build(config, frame_hw, names, distance_weight=distance_weight)


def _grad_blocks(fwd, mesh, u, key_data, base, feats, prob):
    def local(uu, kd, b, f, p):
        (value, boxes), grad = fwd.value_and_grad(uu, kd, b, f, p)
        return value, boxes, grad

    return jax.shard_map(local, mesh=mesh, in_specs=(P(AXIS), P(), P(), P(), P()), out_specs=(P(AXIS), P(AXIS), P(AXIS)),
                         check_vma=False)(u, key_data, base, feats, prob)


class _Sequences:
    """Frames, padded problems and features of the search's sequences, kept while they fit in ``limit`` bytes."""

    def __init__(self, load: Callable, limit: int):
        self.load, self.limit, self.used = load, limit, 0
        self.frames: dict[str, np.ndarray] = {}
        self.feats: dict[str, object] = {}

    def get_frames(self, seq) -> np.ndarray:
        if seq.name in self.frames:
            return self.frames[seq.name]
        frames, error = None, None
        try:
            frames = np.asarray(self.load(seq))
            check_box(seq.init_box, *frames.shape[1:3])
            if frames.shape[0] < 2:
                error = DataError(f"{seq.name}: tuning needs at least 2 frames, it has {frames.shape[0]}")
        except ValueError as exc:  # DataError included
            error = DataError(f"{seq.name}: initial {exc}" if frames is not None else str(exc))
        agree(error, DataError)  # every process stops together, with one message
        if self.used + frames.nbytes <= self.limit:
            self.frames[seq.name] = frames
            self.used += frames.nbytes
        return frames


def _leaves(tree) -> list:
    return [np.asarray(a).tolist() for a in jax.tree_util.tree_leaves(tree)]


def _restore(template, leaves):
    treedef = jax.tree_util.tree_structure(template)
    ref = jax.tree_util.tree_leaves(template)
    return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(np.asarray(v), np.asarray(r).dtype) for v, r in zip(leaves, ref)])


def _iterate_to_json(it: Iterate) -> dict:
    d = dataclasses.asdict(it)
    for k in ("auc", "precision_20", "success_50"):
        d[k] = np.asarray(d[k]).tolist()
    return d


def _iterate_from_json(d: dict) -> Iterate:
    d = dict(d)
    for k in ("auc", "precision_20", "success_50"):
        d[k] = np.asarray(d[k], np.float64)
    d["cost"] = Cost(**d["cost"])
    return Iterate(**d)


class Gradients(NamedTuple):
    """What :func:`value_and_grad` returns for ``S`` starts on one sequence of ``T`` frames.

    Attributes:
      loss: ``(S,)`` surrogate (:func:`jaxsal.tune.loss.sequence_loss`).
      boxes: ``(S, T, 4)`` OTB boxes of the forward pass (row 0 the start box).
      grad: ``(S, n)`` gradient of ``loss`` in the unconstrained coordinates ``u``.
      features: the sequence's frame features (device arrays), to pass back as ``features=``.
    """

    loss: np.ndarray
    boxes: np.ndarray
    grad: np.ndarray
    features: object


def value_and_grad(key: jax.Array, config: TrackerConfig, base: TrackerParams, names: Sequence[str], frames, groundtruth,
                   u, *, mesh: Mesh | None = None, programs: Programs | None = None,
                   distance_weight: float = loss_mod.DISTANCE_WEIGHT, features=None) -> Gradients:
    """The search's compiled gradient program on one sequence: loss, boxes and gradient for ``S`` starts at once.

    The frames are padded to a multiple of :data:`PAD` (padding frames are
    neither tracked nor scored), the starts to a multiple of the mesh's device
    count and sharded over it; ``programs`` keeps the compiled program, so a
    second call of the same shapes compiles nothing.

    Args:
      key: the tracker's PRNG key.
      config, base: static config and the :class:`~jaxsal.params.TrackerParams` scalars not tuned.
      names: the tuned fields (the columns of ``u``), unchecked (see :func:`check_names`).
      frames: ``(T, H, W, 3)`` uint8 RGB, ``T >= 2``; groundtruth: ``(T, 4)`` OTB boxes, row 0 the start box.
      u: ``(S, n)`` unconstrained values (:func:`jaxsal.tune.transforms.encode`).
      mesh: devices for the starts (default :func:`jaxsal.sweep.config_mesh`).
      programs: compiled programs to reuse (default: a new set).
      distance_weight: of the DIoU loss.
      features: the ``features`` of an earlier call on the same frames (skips their computation).

    Returns:
      :class:`Gradients` (NumPy, cut back to ``S`` starts and ``T`` frames).
    """
    names = tuple(names)
    mesh = config_mesh() if mesh is None else mesh
    programs = Programs() if programs is None else programs
    base = TrackerParams(*(np.float32(v) for v in base))
    frames = np.asarray(frames)
    u = np.asarray(u, np.float32)
    if u.ndim != 2 or u.shape[1] != len(names):
        raise ValueError(f"u must be (S, {len(names)}), got shape {u.shape}")
    n_start, t = u.shape[0], frames.shape[0]
    s_pad = -(-n_start // mesh.devices.size) * mesh.devices.size
    hw = tuple(frames.shape[1:3])
    fwd = _forward(config, hw, names, float(distance_weight))
    prob = loss_mod.problem(frames, np.asarray(groundtruth, np.float32), -(-t // PAD) * PAD)
    rep, shard = NamedSharding(mesh, P()), NamedSharding(mesh, P(AXIS))
    shape_key = (config, hw, prob.frames.shape[0], s_pad, mesh, names, float(distance_weight))
    # the gradient program reads the features, not the frames: one program per canvas, not per frame size
    grad_key = (config, kernel.canvas(config, hw), *shape_key[2:])
    prob_d = loss_mod.Problem(*(put(a, rep) for a in prob))
    base_d = jax.tree_util.tree_map(lambda a: put(a, rep), base)
    if features is None:
        fprog = programs.get("tune-features", shape_key[:3], lambda: jax.jit(fwd.features, out_shardings=rep), (base_d, prob_d.frames))
        features = fprog(base_d, prob_d.frames)
    upad = np.concatenate([u, np.repeat(u[:1], s_pad - n_start, axis=0)])
    key_data = np.asarray(jax.random.key_data(key))
    args = (put(upad, shard), put(key_data, rep), base_d, features, prob_d._replace(frames=None))
    gprog = programs.get("tune-gradient", grad_key, lambda: jax.jit(functools.partial(_grad_blocks, fwd, mesh),
                                                                     out_shardings=(shard, shard, shard)), args)
    value, boxes, grad = (fetch(a)[:n_start] for a in gprog(*args))
    return Gradients(value, boxes[:, :t], grad, features)


# --------------------------------------------------------------------------- the search


def search(
    key: jax.Array,
    config: TrackerConfig,
    base: TrackerParams,
    names: Sequence[str],
    sequences: Sequence,
    starts,
    *,
    steps: int,
    learning_rate: float = LEARNING_RATE,
    optimizer: optax.GradientTransformation | None = None,
    batch_sequences: int | None = None,
    eval_every: int = 1,
    score_from_gradient: bool = True,
    seed: int = 0,
    distance_weight: float = loss_mod.DISTANCE_WEIGHT,
    mesh: Mesh | None = None,
    block: int | None = None,
    store: str | Path | None = None,
    checkpoint: str | Path | None = None,
    load_frames: Callable | None = None,
    programs: Programs | None = None,
    progress: Callable[[int], None] | None = None,
    on_step: Callable[[int, np.ndarray], None] | None = None,
    cache_bytes: int = 2 << 30,
    screen_top: int | None = None,
) -> SearchResult:
    """Gradient search of ``names`` from ``S`` starts on ``sequences`` (see the module docstring).

    Args:
      key: the tracker's PRNG key (every start and sequence uses it, as
        :func:`jaxsal.sweep.evaluate_params` does).
      config: static :class:`~jaxsal.config.TrackerConfig`.
      base: :class:`~jaxsal.params.TrackerParams` (scalars) for every field not tuned.
      names: the fields to tune (:func:`check_names`).
      sequences: :class:`jaxsal.datasets.Sequence` objects with ground truth (at least 2 frames).
      starts: ``(S, n)`` starting values (columns in the order of ``names``), e.g. :func:`random_starts`;
        with ``screen_top``, the ``(K, n)`` pool the starts are screened from.
      steps: optimiser updates (iterates ``0..steps``).
      learning_rate: of the default ``optax.adam``, in unconstrained units per step.
      optimizer: any optax transformation instead (it then takes part in
        resuming only through ``learning_rate``: change the checkpoint if you change it).
      batch_sequences: sequences per step (default: all).
      eval_every: score the iterates every this many steps (and at the end).
      score_from_gradient: with the whole set as minibatch, score iterate ``k``
        from step ``k``'s forward pass instead of running it again.
      seed: seed of the minibatch draws.
      distance_weight: of the DIoU loss (:func:`jaxsal.tune.loss.frame_loss`).
      mesh: devices for the starts (default: every device, :func:`jaxsal.sweep.config_mesh`).
      block: settings per device per compiled call of the scoring sweep.
      store: folder of resumable per-(iterate, sequence) results (``store/runs``).
      checkpoint: file for the search state (resume); ``None``: none.
      load_frames: ``seq -> (T, H, W, 3) uint8`` (default :func:`jaxsal.datasets.load_frames`).
      programs: compiled programs to reuse across searches.
      progress: called with tracker frames done (gradient and scoring frames alike).
      on_step: called with ``(step, losses (S,))`` after each update.
      cache_bytes: frames kept in memory across steps (beyond it they are decoded again).
      screen_top: score every row of ``starts`` first and descend from the ``screen_top`` best
        (see the module docstring); ``None``: descend from every row.

    Returns:
      :class:`SearchResult`.

    Raises:
      TuneError: bad names or starts; DataError: bad sequences.
    """
    from jaxsal import datasets

    t_start = time.perf_counter()
    names = check_names(config, names)
    x0 = _check_starts(base, names, starts)
    base = TrackerParams(*(np.float32(v) for v in check_params(base)))
    if int(steps) < 0 or int(eval_every) < 1:
        raise TuneError(f"steps must be >= 0 and eval_every >= 1, got {steps}, {eval_every}")
    seqs = list(sequences)
    if not seqs:
        raise TuneError("no sequences to tune on")
    for s in seqs:
        if s.groundtruth is None:
            raise DataError(f"{s.name}: tuning needs ground truth")
    n_batch = len(seqs) if batch_sequences is None else int(batch_sequences)
    if not 1 <= n_batch <= len(seqs):
        raise TuneError(f"batch_sequences must be between 1 and {len(seqs)}, got {batch_sequences}")
    full = n_batch == len(seqs)
    mesh = config_mesh() if mesh is None else mesh
    if screen_top is not None and not 1 <= int(screen_top) <= x0.shape[0]:
        raise TuneError(f"screen_top must be between 1 and the pool's {x0.shape[0]} rows, got {screen_top}")
    n_start = x0.shape[0] if screen_top is None else int(screen_top)
    user_block = block
    block = min(DEFAULT_BLOCK, n_start) if block is None else int(block)
    programs = Programs() if programs is None else programs
    stats = programs.stats
    opt = optax.adam(learning_rate) if optimizer is None else optimizer
    u = jnp.asarray(encode(names, x0[:n_start]))  # with screen_top: replaced by the screen's best
    opt_state = opt.init(u)
    key_data = np.asarray(jax.random.key_data(key))
    box_store = Store(store, writer=jax.process_index() == 0)
    cache = _Sequences(datasets.load_frames if load_frames is None else load_frames, int(cache_bytes))
    tags = [run_tag(s, block) for s in seqs]
    tag = hashlib.sha1(json.dumps({
        "config": dataclasses.asdict(config), "base": [float(v) for v in base], "names": names, "starts": x0.tolist(),
        "sequences": tags, "lr": float(learning_rate), "custom_optimizer": optimizer is not None, "batch": n_batch,
        "eval_every": int(eval_every), "score_from_gradient": bool(score_from_gradient), "seed": int(seed),
        "distance_weight": float(distance_weight), "key": key_data.tolist(),
        **({} if screen_top is None else {"screen_top": n_start}),
    }, sort_keys=True, default=str).encode()).hexdigest()
    all_equal(tag.encode(), "the processes see different searches or datasets")

    state = {"step": 0, "iterates": [], "losses": [], "cost": Cost(), "stopped": None, "screened": None}
    ck = None if checkpoint is None else Path(checkpoint)
    if ck is not None and ck.is_file():
        try:
            doc = json.loads(ck.read_text())
        except (OSError, ValueError):
            doc = None
        if isinstance(doc, dict) and doc.get("tag") == tag:
            u = jnp.asarray(np.asarray(doc["u"], np.float32))
            opt_state = _restore(opt_state, doc["opt_state"])
            state = {"step": int(doc["step"]), "iterates": [_iterate_from_json(d) for d in doc["iterates"]],
                     "losses": [list(r) for r in doc["losses"]], "cost": Cost(**doc["cost"]), "stopped": doc["stopped"],
                     "screened": doc.get("screened")}
    if jax.process_count() > 1:  # process 0's checkpoint decides
        from jax.experimental import multihost_utils

        mine = np.asarray([state["step"], state["screened"] is not None], np.int32)
        if not np.array_equal(np.asarray(multihost_utils.broadcast_one_to_all(mine)), mine):
            raise ValueError("the processes resume from different checkpoints; give them one shared --out")

    def save():
        if ck is None or jax.process_index() != 0:
            return
        atomic_write_text(ck, json.dumps({
            "tag": tag, "step": state["step"], "u": np.asarray(u).tolist(), "opt_state": _leaves(opt_state),
            "iterates": [_iterate_to_json(it) for it in state["iterates"]], "losses": state["losses"],
            "cost": dataclasses.asdict(state["cost"]), "stopped": state["stopped"], "names": names,
            "screened": state["screened"],
        }))

    def values_of(uu) -> np.ndarray:
        return np.asarray(decode(names, uu), np.float64)[:n_start]

    def record(step, vals, scores, losses, source):
        """Append one iterate per start; ``scores[s]`` = ``(auc, p20, s50)`` arrays over sequences."""
        for s in range(n_start):
            v = {n: float(np.float32(vals[s, i])) for i, n in enumerate(names)}
            state["iterates"].append(Iterate(
                step, s, v, config_id(config, {**_row(base), **v}, key), *scores[s],
                float(losses[s]) if losses is not None else math.nan, dataclasses.replace(state["cost"]), source))

    def evaluate(step, uu, losses):
        vals = values_of(uu)
        rows = [dict(zip(names, r.tolist())) for r in vals]
        res = evaluate_params(key, config, stack_params(rows, base), seqs, mesh=mesh, block=block, store=store,
                              load_frames=cache.get_frames, progress=progress)
        state["cost"].forward_frames += n_start * sum(int(s.num_frames) - 1 for s in seqs)
        record(step, vals, [(res.auc[s], res.precision_20[s], res.success_50[s]) for s in range(n_start)], losses, "evaluate")

    def gradient(seq, uu):
        frames = cache.get_frames(seq)
        t = frames.shape[0]
        out = value_and_grad(key, config, base, names, frames, seq.groundtruth, uu, mesh=mesh, programs=programs,
                             distance_weight=distance_weight, features=cache.feats.get(seq.name))
        if seq.name in cache.frames:
            cache.feats[seq.name] = out.features
        n = n_start * (t - 1)
        state["cost"].gradient_frames += n
        stats.config_frames += n
        if progress is not None:
            progress(n)
        return out.loss, out.boxes, out.grad

    if screen_top is not None and state["screened"] is None:
        # Score the pool (one forward sweep), each candidate counted at its own cost in pool order.
        rows = [dict(zip(names, r.tolist())) for r in x0]
        res = evaluate_params(key, config, stack_params(rows, base), seqs, mesh=mesh, store=store,
                              block=min(DEFAULT_BLOCK, len(rows)) if user_block is None else int(user_block),
                              load_frames=cache.get_frames, progress=progress)
        per = sum(int(s.num_frames) - 1 for s in seqs)
        for i, r in enumerate(rows):
            state["cost"].forward_frames += per
            v = {n: float(np.float32(x)) for n, x in r.items()}
            state["iterates"].append(Iterate(-1, i, v, config_id(config, {**_row(base), **v}, key), res.auc[i],
                                             res.precision_20[i], res.success_50[i], math.nan,
                                             dataclasses.replace(state["cost"]), "screen"))
        means = np.nan_to_num(np.mean(res.auc, axis=1), nan=-np.inf)
        top = np.asarray(sorted(range(len(rows)), key=lambda i: (-means[i], i))[:n_start], np.int32)
        if jax.process_count() > 1:  # one choice for every process (process 0's)
            from jax.experimental import multihost_utils

            top = np.asarray(multihost_utils.broadcast_one_to_all(top), np.int32)
        state["screened"] = [int(i) for i in top]
        u = jnp.asarray(encode(names, x0[top]))
        opt_state = opt.init(u)
        save()

    while not state["stopped"]:
        step = state["step"]
        scored = any(it.step == step for it in state["iterates"])
        # Step 0's settings are the screen's best rows (to float32 round-off through u): not scored again.
        seen = scored or (step == 0 and state["screened"] is not None)
        if step >= int(steps):
            if not seen:
                evaluate(step, u, None)
                save()
            break
        batch = (np.arange(len(seqs)) if full else
                 np.sort(np.random.default_rng([int(seed), step]).permutation(len(seqs))[:n_batch]))
        free = full and score_from_gradient and not scored
        losses, grads, scores = [], [], [[[], [], []] for _ in range(n_start)]
        for si in batch:
            seq = seqs[si]
            value, boxes, grad = gradient(seq, u)
            losses.append(value)
            grads.append(grad)
            if not (np.all(np.isfinite(value)) and np.all(np.isfinite(grad))):
                state["stopped"] = _non_finite(step, names, value, grad, seq.name)
                break
            if free:
                for s in range(n_start):
                    ev = metrics.evaluate(np.asarray(boxes[s], np.float64), seq.groundtruth)
                    for j, m in enumerate(("auc", "precision_20", "success_50")):
                        scores[s][j].append(ev[m])
                    _store_record(box_store, config, base, names, key, values_of(u)[s], seq, tags[si], ev)
        if state["stopped"]:
            if not seen:
                evaluate(step, u, None)
            save()
            break
        mean_loss = np.mean(np.stack(losses), axis=0)
        if free:
            record(step, values_of(u), [tuple(np.asarray(v, np.float64) for v in sc) for sc in scores], mean_loss, "gradient")
        elif not seen and step % int(eval_every) == 0:
            evaluate(step, u, mean_loss)
        g = jnp.asarray(np.mean(np.stack(grads), axis=0))
        updates, opt_state = opt.update(g, opt_state, u)
        u = optax.apply_updates(u, updates)
        state["losses"].append(mean_loss.tolist())
        state["step"] = step + 1
        save()
        if on_step is not None:
            on_step(step, mean_loss)

    its = state["iterates"]
    best = max(range(len(its)), key=lambda i: (its[i].mean_auc, -i)) if its else -1
    stats.run_seconds += time.perf_counter() - t_start
    return SearchResult(names, [s.name for s in seqs], its, np.asarray(state["losses"], np.float64).reshape(-1, n_start),
                        best, state["step"], state["stopped"], state["cost"], stats, state["screened"])


def _non_finite(step: int, names, value: np.ndarray, grad: np.ndarray, sequence: str) -> str:
    """The one-line reason a search stops on a NaN / infinite gradient (or loss)."""
    bad = np.argwhere(~np.isfinite(grad))
    if len(bad):
        s, i = (int(j) for j in bad[0])
        v, what = grad[s, i], f"the gradient of {names[i]}"
    else:
        s = int(np.flatnonzero(~np.isfinite(value))[0])
        v, what = value[s], "the loss"
    return (f"step {step}: {what} is {'NaN' if np.isnan(v) else 'infinite'} (start {s}, sequence {sequence}); "
            "stopped, keeping the iterates found so far")


def _row(params: TrackerParams) -> dict[str, float]:
    return {k: float(v) for k, v in zip(TrackerParams._fields, params)}


def _store_record(store: Store, config, base, names, key, values, seq, tag, ev) -> None:
    """The sweep store's record of one (iterate, sequence) scored from its gradient pass."""
    row = {**_row(base), **{n: float(np.float32(v)) for n, v in zip(names, values)}}
    cid = config_id(config, row, key)
    store.save(seq.name, {"config": cid, "sequence": seq.name, "run": {**tag, "program": "tune-gradient"},
                          **{k: ev[k] for k in ("auc", "precision_20", "success_50", "mean_iou", "n_frames")}})
