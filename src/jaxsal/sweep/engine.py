"""One sequence, ``P`` tracker settings: frame features once, settings in fixed per-device blocks.

:func:`sweep_sequence` tracks a sequence with a batch of
:class:`~jaxsal.params.TrackerParams` (every leaf of shape ``(P,)``) using the
public kernel (:func:`jaxsal.kernel.build`). Per ``config.chunk`` frames:

* the frame-only features are computed **once** for every setting that agrees
  on :data:`~jaxsal.params.FEATURE_PARAMS` (settings are grouped by them);
* the settings then advance in calls of ``block`` settings **per device**:
  ``vmap`` over a block, ``lax.scan`` over the chunk's frames, the block axis
  sharded over the mesh (:func:`jax.shard_map`; features replicated, no
  collective inside the step, so the shard_map bodies skip JAX's varying-axis
  type check, ``check_vma=False``: the solver's loops carry per-setting
  values). A group is padded with copies of its first
  row to a multiple of ``block x devices``; padding rows are dropped.

Every setting therefore runs through the same compiled per-device program,
whatever the number of devices or processes, so 1, 2, 4 or 8 devices give
bit-identical boxes (tested, with and without the correlation template), and
so does the position of a setting in its block.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxsal import kernel
from jaxsal.config import TrackerConfig
from jaxsal.params import FEATURE_PARAMS, TrackerParams, check_params
from jaxsal.sweep.mesh import AXIS, config_mesh, fetch, put
from jaxsal.sweep.programs import Programs
from jaxsal.tracker import check_box, check_frames, frame_keys

__all__ = ["DEFAULT_BLOCK", "plan", "sweep_sequence"]

DEFAULT_BLOCK = 8


def _feature_values(params: TrackerParams) -> np.ndarray:
    """``(P, F)`` float32 values of the feature parameters per setting."""
    return np.stack([np.asarray(getattr(params, f), np.float32).reshape(-1) for f in FEATURE_PARAMS], axis=-1)


def plan(params: TrackerParams, block: int, n_dev: int) -> list[np.ndarray]:
    """Row indices of each compiled call: settings grouped by their feature
    parameters (groups in first-appearance order), each group cut in order
    into calls of at most ``block * n_dev`` rows (one call never mixes groups)."""
    feats = _feature_values(params)
    per_call = block * n_dev
    out = []
    for value in dict.fromkeys(map(bytes, feats)):
        rows = np.flatnonzero([bytes(v) == value for v in feats])
        out += [rows[i : i + per_call] for i in range(0, len(rows), per_call)]
    return out


def _pad_rows(params: TrackerParams, idx: np.ndarray, size: int) -> TrackerParams:
    """Rows ``idx`` of ``params`` padded to ``size`` rows with copies of the first."""
    full = np.concatenate([idx, np.full(size - len(idx), idx[0])])
    return TrackerParams(*(np.asarray(v, np.float32)[full] for v in params))


# --------------------------------------------------------------------------- programs


def _first_features(k: kernel.Kernel, params, frame, next_frame):
    prev = None if next_frame is None else k.intensity(next_frame)  # |I_1 - I_0|, as track does
    return jax.tree_util.tree_map(lambda a: a[0], k.features(params, frame[None], prev))


def _init_blocks(k: kernel.Kernel, mesh, params, feats, box, key_data):
    def local(p, f, b, kd):
        key = jax.random.wrap_key_data(kd)
        return jax.vmap(lambda q: k.init(key, q, f, b))(p)

    return jax.shard_map(local, mesh=mesh, in_specs=(P(AXIS), P(), P(), P()), out_specs=P(AXIS),
                         check_vma=False)(params, feats, box, key_data)


def _chunk_features(k: kernel.Kernel, params, frames, prev_intensity):
    feats = k.features(params, frames, prev_intensity)
    return feats, feats.intensity[-1]  # the next chunk's motion reference (padding repeats the last frame)


def _step_blocks(k: kernel.Kernel, mesh, params, states, feats, key_data, valid):
    def local(p, s, f, kd, ok):
        keys = jax.random.wrap_key_data(kd)
        s, info = jax.vmap(lambda q, st: k.scan(keys, q, st, f, ok))(p, s)
        return s, info.box

    spec = (P(AXIS), P(AXIS), P(), P(), P())
    return jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=(P(AXIS), P(AXIS)),
                         check_vma=False)(params, states, feats, key_data, valid)


def sweep_sequence(
    key: jax.Array,
    config: TrackerConfig,
    params: TrackerParams,
    frames: np.ndarray,
    box,
    *,
    mesh: Mesh | None = None,
    block: int = DEFAULT_BLOCK,
    calls: Sequence[np.ndarray] | None = None,
    programs: Programs | None = None,
    progress: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Track one sequence with ``P`` parameter settings at once.

    Args:
      key: PRNG key, shared by every setting (row ``p`` gets the boxes
        :func:`jaxsal.tracker.track` gives it alone, up to float round-off).
      config: static :class:`~jaxsal.config.TrackerConfig`.
      params: :class:`~jaxsal.params.TrackerParams` whose leaves are ``(P,)``.
      frames: ``(T, H, W, 3)`` RGB (NumPy, ``uint8`` or float in ``[0, 1]``).
      box: OTB ``(x, y, w, h)`` of the target in frame 0.
      mesh: devices to shard the settings over (default :func:`~jaxsal.sweep.mesh.config_mesh`).
      block: settings per device per compiled call.
      calls: explicit row groups of the calls (default :func:`plan`); each must
        share its feature parameters and hold at most ``block x devices`` rows.
      programs: the sweep's compiled programs (reused across sequences of one size).
      progress: called with the number of configuration-frames done after each chunk.

    Returns:
      ``(P, T, 4)`` float64 OTB boxes per setting; ``[:, 0]`` is ``box``.

    Example:
      >>> import jax
      >>> from jaxsal import params, presets, sweep, synthetic
      >>> clip = synthetic.synthetic_clip(n_frames=6, height=48, width=64)
      >>> batch = params.stack_params([{"lam": 10.0}, {"lam": 25.0}, {"sigma_pos": 0.1}])
      >>> cfg, _ = presets.preset("color", n_particles=16, chunk=4)
      >>> sweep.sweep_sequence(jax.random.key(0), cfg, batch, clip.frames, clip.boxes[0], block=2).shape
      (3, 6, 4)
    """
    frames = frames if isinstance(frames, np.ndarray) else np.asarray(frames)
    check_frames(frames)
    params = check_params(params, batched=True)
    params = TrackerParams(*(np.asarray(v) for v in params))
    n_rows = params.lam.shape[0]
    if int(block) < 1:
        raise ValueError(f"block must be a positive integer, got {block}")
    block = int(block)
    mesh = config_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    per_call = block * n_dev
    calls = plan(params, block, n_dev) if calls is None else [np.asarray(c) for c in calls]
    feats_of = _feature_values(params)
    for rows in calls:
        if len(rows) > per_call or len({bytes(v) for v in feats_of[rows]}) != 1:
            raise ValueError(f"every call must share its feature parameters and hold at most {per_call} rows")
    programs = Programs() if programs is None else programs
    t_total, height, width = frames.shape[:3]
    frame_hw = (height, width)
    k = kernel.build(config, frame_hw)
    box_g = np.asarray(check_box(box, height, width), np.float32)
    rep = NamedSharding(mesh, P())
    shard = NamedSharding(mesh, P(AXIS))
    shape_key = (config, frame_hw, str(frames.dtype), block, mesh, t_total > 1)
    # init and the steps take their shapes from the features' canvases: one program for every frame
    # size with the same canvas (kernel.canvas)
    canvas_key = (config, kernel.canvas(config, frame_hw), block, mesh)
    c = config.chunk
    out = np.full((n_rows, t_total, 4), np.nan)
    out[:, 0] = box_g

    groups: dict[bytes, list[np.ndarray]] = {}
    for rows in calls:
        groups.setdefault(bytes(feats_of[rows[0]]), []).append(rows)

    first = put(frames[0], rep)
    nxt = put(frames[1], rep) if t_total > 1 else None
    key0 = put(np.asarray(jax.random.key_data(jax.random.fold_in(key, 0))), rep)
    box_r = put(box_g, rep)
    for group in groups.values():
        first_row = int(group[0][0])
        lead = jax.tree_util.tree_map(lambda v, r=first_row: put(v[r], rep), params)  # carries the group's feature parameters
        args = (lead, first, nxt)
        fprog = programs.get("first", shape_key, lambda: jax.jit(functools.partial(_first_features, k), out_shardings=rep), args)
        feats0 = fprog(*args)
        states = []
        for rows in group:
            prm = jax.tree_util.tree_map(lambda a: put(a, shard), _pad_rows(params, rows, per_call))
            args = (prm, feats0, box_r, key0)
            iprog = programs.get("init", canvas_key, lambda: jax.jit(functools.partial(_init_blocks, k, mesh), out_shardings=shard), args)
            states.append((prm, iprog(*args)))
        prev = feats0.intensity
        for start in range(1, t_total, c):
            stop = min(start + c, t_total)
            n = stop - start
            chunk = frames[start:stop]
            valid = np.arange(c) < n
            if n < c:
                chunk = np.concatenate([chunk, np.repeat(chunk[-1:], c - n, axis=0)])
            args = (lead, put(chunk, rep), prev)
            cprog = programs.get("features", shape_key, lambda: jax.jit(functools.partial(_chunk_features, k), out_shardings=rep), args)
            feats, prev = cprog(*args)
            kd = put(np.asarray(jax.random.key_data(frame_keys(key, start, c))), rep)
            ok = put(valid, rep)
            for i, (prm, st) in enumerate(states):
                args = (prm, st, feats, kd, ok)
                sprog = programs.get("steps", canvas_key, lambda: jax.jit(functools.partial(_step_blocks, k, mesh),
                                                                          out_shardings=(shard, shard)), args)
                st, boxes = sprog(*args)
                states[i] = (prm, st)
                rows = group[i]
                out[rows, start:stop] = fetch(boxes)[: len(rows), :n]
                if progress is not None:
                    progress(len(rows) * n)
            programs.stats.config_frames += sum(len(r) for r in group) * n
    return out
