"""Box histograms with outside samples masked (the old ``histogram._hard_sums``) against the dropped segment, in one process.

Every box histogram is one scatter-add of its samples' kernel weights into
``seg + bin``. A sample outside the map used to add ``where(inside, weight,
0)`` to its segment; XLA:CPU computed those masked weights in a fusion of
their own per box, re-deriving every sample's position. Now the sample adds
its constant weight to one more segment, dropped afterwards (the kept sums
bit for bit the same). This builds the kernel's ``scan`` (the public
:func:`jaxsal.kernel.build`, precomputed features, 3 chunks of 32 DragonBaby
frames at 640x360, N = 256) of each preset twice in this process, once traced
with each ``_hard_sums``, checks the boxes are bit for bit the same, and times
the two alternating (``--rounds`` rounds, the order swapped every round;
median per frame). XLA flags and lowering as the ``jaxsal`` command sets them
(``jaxsal.xla_flags.apply()``, ``unroll_threefry()``) unless ``--xla-default``.

    .venv/bin/python experiments/ab_histogram.py

Writes experiments/results/ab_histogram.{md,json} (``ab_histogram.xla_default.*`` with ``--xla-default``).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default="full,fused,color,saliency")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--xla-default", action="store_true", help="JAX's default XLA flags (no jaxsal.xla_flags.apply())")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    from jaxsal import xla_flags

    if not args.xla_default:
        xla_flags.apply()
        xla_flags.unroll_threefry()
    import _machine
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsal import datasets, histogram, kernel, presets, tracker
    from jaxsal.params import check_params

    t_all, load0 = time.time(), os.getloadavg()
    seq = datasets.load_sequence(DATA / "DragonBaby")
    frames = np.asarray(datasets.load_frames(seq)[:97])
    hw = tuple(frames.shape[1:3])
    def masked(offsets, weights, seg, n_seg, bin_map, weight_map, box):  # _hard_sums before this change
        flat, inside, idx = histogram._hard_reads(offsets, seg, bin_map, box)
        w = jnp.where(inside, jnp.asarray(weights), 0.0)
        if weight_map is not None:
            w = w * jnp.asarray(weight_map, jnp.float32).reshape(-1)[flat]
        return jax.ops.segment_sum(w, idx, num_segments=n_seg, indices_are_sorted=False)

    variants = {"masked": masked, "dropped": histogram._hard_sums}
    rows = {}
    for mode in args.presets.split(","):
        cfg, prm = presets.preset(mode, n_particles=256)
        prm = check_params(prm)
        key = jax.random.key(0)
        state, _ = tracker._init_program(cfg, hw, None, jax.random.fold_in(key, 0), prm, jnp.asarray(frames[0]),
                                         jnp.asarray(seq.init_box, jnp.float32), jnp.asarray(frames[1]))
        feats = [tracker._chunk_features(cfg, hw, None, prm, state, jnp.asarray(frames[1 + 32 * i:33 + 32 * i]))
                 for i in range(3)]
        k = kernel.build(cfg, hw)
        valid = jnp.ones(32, bool)
        keys = [tracker.frame_keys(key, 1 + 32 * i, 32) for i in range(3)]
        progs, compile_s = {}, {}
        for name, fn in variants.items():
            histogram._hard_sums = fn
            try:
                t0 = time.perf_counter()
                progs[name] = jax.jit(lambda *a, k=k: k.scan(*a)).lower(keys[0], prm, state, feats[0], valid).compile()
                compile_s[name] = time.perf_counter() - t0
            finally:
                histogram._hard_sums = variants["dropped"]

        def run(p, state=state, keys=keys, prm=prm, feats=feats, valid=valid):
            s, boxes = state, []
            for i in range(3):
                s, info = p(keys[i], prm, s, feats[i], valid)
                boxes.append(np.asarray(info.box))  # waits
            return np.concatenate(boxes)

        sha = {n: hashlib.sha1(run(p).tobytes()).hexdigest()[:16] for n, p in progs.items()}
        ts = {n: [] for n in progs}
        for r in range(args.rounds):
            for n in (list(progs) if r % 2 == 0 else list(progs)[::-1]):
                t0 = time.perf_counter()
                run(progs[n])
                ts[n].append((time.perf_counter() - t0) / 96)
        med = {n: 1e3 * float(np.median(v)) for n, v in ts.items()}
        rows[mode] = {"ms_per_frame": med, "speedup": med["masked"] / med["dropped"], "compile_s": compile_s,
                      "boxes_sha1": sha, "boxes_equal": len(set(sha.values())) == 1, "times_ms": {n: [1e3 * x for x in v] for n, v in ts.items()}}
        print(mode, {n: round(v, 3) for n, v in med.items()}, f"{rows[mode]['speedup']:.3f}x", sha, flush=True)

    flags = os.environ.get("XLA_FLAGS", "")
    doc = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "machine": _machine.cpu(),
           "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__, "source": _machine.source(),
           "xla_flags": flags, "load_start": load0, "load_end": os.getloadavg(), "wall_s": time.time() - t_all,
           "rounds": args.rounds, "rows": rows}
    stem = "ab_histogram.xla_default" if args.xla_default else "ab_histogram"
    out = HERE / "results"
    (out / f"{stem}.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# Box histograms: outside samples masked (before) against added to a dropped segment (`histogram._hard_sums`)", "",
             f"Reproduce: `.venv/bin/python experiments/ab_histogram.py{' --xla-default' if args.xla_default else ''}`", "",
             f"{doc['date']}: {doc['machine']}, {doc['cores']} cores; Python {doc['python']}, JAX {doc['jax']}; source "
             f"{doc['source']}; `XLA_FLAGS={flags}`. Load average at start {[round(x, 2) for x in load0]}, at end "
             f"{[round(x, 2) for x in doc['load_end']]}; {doc['wall_s']:.0f} s.", "",
             "The kernel's `scan` over 3 chunks of 32 DragonBaby frames (640x360, N = 256, features precomputed), "
             f"compiled once with each `_hard_sums` in this process; median over {args.rounds} rounds, alternating.", "",
             "| preset | masked ms/frame | dropped segment ms/frame | speed-up | compile s (masked / dropped) | boxes |",
             "|---|---|---|---|---|---|"]
    for mode, r in rows.items():
        m, c = r["ms_per_frame"], r["compile_s"]
        lines.append(f"| {mode} | {m['masked']:.3f} | {m['dropped']:.3f} | **{r['speedup']:.2f}x** | {c['masked']:.1f} / "
                     f"{c['dropped']:.1f} | {'bit for bit the same' if r['boxes_equal'] else '**differ**'} |")
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("wrote", out / f"{stem}.md", flush=True)


if __name__ == "__main__":
    main()
