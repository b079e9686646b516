"""The particle-step A/B the scan experiments share (ab_scan, ab_threefry, ab_histogram).

One preset's tracker on DragonBaby's first 97 frames (640x360, N = 256): the
state after ``init`` on frame 0, the precomputed features of 3 chunks of 32
frames, and the public kernel's ``scan`` over them (:func:`setup`);
:func:`run` tracks the 96 frames with a compiled scan and returns their boxes;
:func:`compare` compiles one scan per variant in this process (each variant a
context manager that changes how the step is traced), hashes the boxes and
times the variants alternating. Imports jaxsal lazily, so a child process
can point ``PYTHONPATH`` at another tree first.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, NamedTuple

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "otb"
CHUNKS, CHUNK = 3, 32
FRAMES = CHUNKS * CHUNK  # tracked frames (after frame 0)

__all__ = ["Scan", "load", "setup", "compile_scan", "run", "sha1", "compare"]


class Scan(NamedTuple):
    kernel: Any
    params: Any
    state: Any
    feats: list
    keys: list
    valid: Any


def load():
    """DragonBaby and its first ``FRAMES + 1`` frames."""
    import numpy as np

    from jaxsal import datasets

    seq = datasets.load_sequence(DATA / "DragonBaby")
    return seq, np.asarray(datasets.load_frames(seq)[:FRAMES + 1])


def setup(mode: str, seq, frames) -> Scan:
    """Preset ``mode`` at N = 256: the state after ``init`` and the chunks' features, keys and validity."""
    import jax
    import jax.numpy as jnp

    from jaxsal import kernel, presets, tracker
    from jaxsal.params import check_params

    hw = tuple(frames.shape[1:3])
    cfg, prm = presets.preset(mode, n_particles=256)
    prm = check_params(prm)
    key = jax.random.key(0)
    state, _ = tracker._init_program(cfg, hw, None, jax.random.fold_in(key, 0), prm, jnp.asarray(frames[0]),
                                     jnp.asarray(seq.init_box, jnp.float32), jnp.asarray(frames[1]))
    feats = [tracker._chunk_features(cfg, hw, None, prm, state.prev_intensity, jnp.asarray(frames[1 + CHUNK * i:1 + CHUNK * (i + 1)]))
             for i in range(CHUNKS)]
    keys = [tracker.frame_keys(key, 1 + CHUNK * i, CHUNK) for i in range(CHUNKS)]
    return Scan(kernel.build(cfg, hw), prm, state, feats, keys, jnp.ones(CHUNK, bool))


def compile_scan(s: Scan):
    """The kernel's scan, traced anew (a new function: no trace shared with an earlier variant) and compiled."""
    import jax

    k = s.kernel
    return jax.jit(lambda *a: k.scan(*a)).lower(s.keys[0], s.params, s.state, s.feats[0], s.valid).compile()


def run(prog, s: Scan):
    """The ``FRAMES`` boxes of ``prog`` (a compiled or jitted scan), chunk after chunk."""
    import numpy as np

    state, boxes = s.state, []
    for i in range(CHUNKS):
        state, info = prog(s.keys[i], s.params, state, s.feats[i], s.valid)
        boxes.append(np.asarray(info.box))  # waits
    return np.concatenate(boxes)


def sha1(boxes) -> str:
    return hashlib.sha1(boxes.tobytes()).hexdigest()[:16]


def compare(modes: list[str], variants: dict[str, Callable[[], AbstractContextManager]], rounds: int) -> dict:
    """Per preset: each variant's scan compiled under its context, the boxes' hashes, and the median ms a frame
    over ``rounds`` rounds calling every variant once (the order reversed every other round)."""
    import numpy as np

    seq, frames = load()
    rows = {}
    for mode in modes:
        s = setup(mode, seq, frames)
        progs, compile_s = {}, {}
        for name, ctx in variants.items():
            with ctx():
                t0 = time.perf_counter()
                progs[name] = compile_scan(s)
                compile_s[name] = time.perf_counter() - t0
        sha = {n: sha1(run(p, s)) for n, p in progs.items()}
        ts = {n: [] for n in progs}
        for r in range(rounds):
            for n in (list(progs) if r % 2 == 0 else list(progs)[::-1]):
                t0 = time.perf_counter()
                run(progs[n], s)
                ts[n].append((time.perf_counter() - t0) / FRAMES)
        med = {n: 1e3 * float(np.median(v)) for n, v in ts.items()}
        first, second = list(variants)
        rows[mode] = {"ms_per_frame": med, "speedup": med[first] / med[second], "compile_s": compile_s,
                      "boxes_sha1": sha, "boxes_equal": len(set(sha.values())) == 1,
                      "times_ms": {n: [1e3 * x for x in v] for n, v in ts.items()}}
        print(mode, {n: round(v, 3) for n, v in med.items()}, f"{rows[mode]['speedup']:.3f}x", sha, flush=True)
    return rows


def report(stem: str, title: str, script: str, xla_default: bool, how: str, labels: dict[str, str], rows: dict,
           rounds: int, t_all: float, load0) -> None:
    """``results/<stem>.{json,md}`` of :func:`compare`'s rows; ``labels``: the two variants' column names,
    ``how``: what the variants were compiled with."""
    import datetime
    import json
    import os
    import platform

    import _machine
    import jax

    flags = os.environ.get("XLA_FLAGS", "")
    doc = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "machine": _machine.cpu(),
           "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__, "source": _machine.source(),
           "xla_flags": flags, "load_start": load0, "load_end": os.getloadavg(), "wall_s": time.time() - t_all,
           "rounds": rounds, "rows": rows}
    out = Path(__file__).resolve().parent / "results"
    (out / f"{stem}.json").write_text(json.dumps(doc, indent=1) + "\n")
    (a, la), (b, lb) = labels.items()
    lines = [title, "", f"Reproduce: `.venv/bin/python experiments/{script}{' --xla-default' if xla_default else ''}`", "",
             f"{doc['date']}: {doc['machine']}, {doc['cores']} cores; Python {doc['python']}, JAX {doc['jax']}; source "
             f"{doc['source']}; `XLA_FLAGS={flags}`. Load average at start {[round(x, 2) for x in load0]}, at end "
             f"{[round(x, 2) for x in doc['load_end']]}; {doc['wall_s']:.0f} s.", "",
             "The kernel's `scan` over 3 chunks of 32 DragonBaby frames (640x360, N = 256, features precomputed), "
             f"compiled once with {how} in this process; median over {rounds} rounds, alternating.", "",
             f"| preset | {la} ms/frame | {lb} ms/frame | speed-up | compile s ({la} / {lb}) | boxes |",
             "|---|---|---|---|---|---|"]
    for mode, r in rows.items():
        m, c = r["ms_per_frame"], r["compile_s"]
        lines.append(f"| {mode} | {m[a]:.3f} | {m[b]:.3f} | **{r['speedup']:.2f}x** | {c[a]:.1f} / "
                     f"{c[b]:.1f} | {'bit for bit the same' if r['boxes_equal'] else '**differ**'} |")
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("wrote", out / f"{stem}.md", flush=True)
