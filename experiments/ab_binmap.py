"""The colour bin map by comparisons (``color.rgb_bin_indices``) against the hue's ``arctan2``: features A/B (issue 15).

``kernel.features`` computes the full-resolution HSI bin map of every frame
(eq. 3). Since this change it calls :func:`jaxsal.color.rgb_bin_indices`,
which for ``uint8`` frames finds the hue bin by comparing ``sqrt(3)|G - B|``
with ``tan(edge)|2R - G - B|`` instead of computing the hue with the
polynomial ``arctan2`` and rounding it (the same bins on all 2^24 colours,
``tests/test_color.py``). This script builds both features programs **in one
process** (the old one by tracing ``kernel.features`` with the old
composition ``hsi_bin_indices(rgb_to_hsi(.))`` in the kernel's namespace),
checks that every output array of the two is bit for bit the same on every
frame of the sequences below, and times them alternating: one frame per call
(``jaxsal.Tracker.update``'s features call) and chunks of 32 frames
(``jaxsal track``'s), at 320x240, 640x360 and 1280x720 (DragonBaby's frames
resized), preset ``full``. Medians over ``--rounds`` rounds after a warm-up.

    .venv/bin/python experiments/ab_binmap.py

Writes experiments/results/ab_binmap.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
SIZES = ((240, 320), (360, 640), (720, 1280))
CHECK = ("DragonBaby", "Couple", "Girl", "MotorRolling", "vot2015_bag", "uav123_10fps_wakeboard3")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()

    import _machine
    import cv2
    import jax
    import numpy as np

    import jaxsal
    from jaxsal import datasets, kernel, presets
    from jaxsal.color import hsi_bin_indices, rgb_to_hsi
    from jaxsal.params import check_params

    t_all = time.time()
    load0 = os.getloadavg()
    cfg, prm = presets.preset("full", n_particles=256)
    prm = check_params(prm)
    new_fn = kernel.rgb_bin_indices

    def old_fn(frame, bins):
        return hsi_bin_indices(rgb_to_hsi(frame), bins)

    def programs(hw):
        """(old, new) jitted features programs for frames of ``hw``, traced with each bin-map function."""
        k = kernel.build(cfg, hw)
        out = []
        for fn in (old_fn, new_fn):
            kernel.rgb_bin_indices = fn
            try:
                jitted = jax.jit(lambda p_, f_: k.features(p_, f_))  # a new function each time: no shared trace cache
                out.append(jitted.lower(prm, jax.ShapeDtypeStruct((1, *hw, 3), np.uint8)).compile())
                out.append(jitted.lower(prm, jax.ShapeDtypeStruct((32, *hw, 3), np.uint8)).compile())
            finally:
                kernel.rgb_bin_indices = new_fn
        return {"old": out[0], "old32": out[1], "new": out[2], "new32": out[3]}

    # 1. The same features, bit for bit, on every frame of the CHECK sequences at their own size.
    checked = []
    for name in CHECK:
        seq = datasets.load_sequence(DATA / name)
        frames = np.asarray(datasets.load_frames(seq))
        hw = tuple(frames.shape[1:3])
        p = programs(hw)
        same, n = True, 0
        for s in range(0, frames.shape[0] - 31, 32):
            chunk = frames[s:s + 32]
            a, b = p["old32"](prm, chunk), p["new32"](prm, chunk)
            same &= all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
                        zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
            n += 32
        checked.append({"sequence": name, "size": f"{hw[1]}x{hw[0]}", "frames": n, "identical": bool(same)})
        print(checked[-1], flush=True)

    # 2. Timing, alternating, per size.
    seq = datasets.load_sequence(DATA / "DragonBaby")
    base = np.asarray(datasets.load_frames(seq))[:64]
    rows = []
    for h, w in SIZES:
        frames = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in base])
        p = programs((h, w))
        # round r: frame r of the 64 (one frame per call) or chunk r % 2 of 32
        inputs = {n: [frames[i:i + 1] for i in range(64)] if n in ("old", "new") else [frames[:32], frames[32:]] for n in p}
        for n in p:
            for i in range(3):
                jax.block_until_ready(p[n](prm, inputs[n][i % len(inputs[n])]))
        ts = {n: [] for n in p}
        order = list(p)
        for r in range(args.rounds):
            for n in order[r % 4:] + order[:r % 4]:
                x = inputs[n][r % len(inputs[n])]
                t0 = time.perf_counter()
                jax.block_until_ready(p[n](prm, x))
                ts[n].append((time.perf_counter() - t0) / x.shape[0])
        med = {n: 1e3 * float(np.median(v)) for n, v in ts.items()}
        rows.append({"size": f"{w}x{h}", "ms_per_frame": med, "speedup_one_frame": med["old"] / med["new"],
                     "speedup_chunk": med["old32"] / med["new32"]})
        print(rows[-1], flush=True)

    doc = {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "machine": _machine.cpu(),
           "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__,
           "source": _machine.source(), "jaxsal_file": jaxsal.__file__, "load_start": load0, "load_end": os.getloadavg(),
           "wall_s": time.time() - t_all, "rounds": args.rounds, "checked": checked, "rows": rows}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ab_binmap.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# Colour bin map by comparisons against the hue's arctan2: the features program (issue 15)", "",
             "Reproduce: `.venv/bin/python experiments/ab_binmap.py`", "",
             f"{doc['date']}: {doc['machine']}, {doc['cores']} cores; Python {doc['python']}, JAX {doc['jax']}; source "
             f"{doc['source']}. Load average at start {[round(x, 2) for x in load0]}, at end "
             f"{[round(x, 2) for x in doc['load_end']]}; {doc['wall_s']:.0f} s.", "",
             "Both programs are `kernel.features` of preset `full`, compiled in this process: *old* traced with the bin map "
             "`hsi_bin_indices(rgb_to_hsi(frame))` (the code before this change), *new* with `rgb_bin_indices(frame)`. "
             f"Times: median over {args.rounds} rounds after a warm-up, the four calls of a round in rotating order; "
             "one frame per call (`Tracker.update`) and chunks of 32 frames (`jaxsal track`), per frame.", "",
             "## Every output array bit for bit the same", "",
             "| sequence | size | frames compared | identical |", "|---|---|---|---|"]
    lines += [f"| {c['sequence']} | {c['size']} | {c['frames']} | {'yes' if c['identical'] else '**no**'} |" for c in checked]
    lines += ["", "## Features program, ms per frame", "",
              "| frames | old, 1 frame | new, 1 frame | speed-up | old, chunk of 32 | new, chunk of 32 | speed-up |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r["ms_per_frame"]
        lines.append(f"| {r['size']} | {m['old']:.3f} | {m['new']:.3f} | **{r['speedup_one_frame']:.2f}x** | {m['old32']:.3f} | "
                     f"{m['new32']:.3f} | **{r['speedup_chunk']:.2f}x** |")
    (out / "ab_binmap.md").write_text("\n".join(lines) + "\n")
    print("wrote", out / "ab_binmap.md", flush=True)


if __name__ == "__main__":
    main()
