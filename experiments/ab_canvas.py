"""What the canvases cost a frame: the kernel with its maps on canvases (``jaxsal.kernel.build``'s
default, ``pad=True``) against maps of exactly the frame's size (``pad=False``), in one process.

DragonBaby's first 97 frames (640x360: colour canvas 384x640, saliency 128x128 against 72x128) and
the same frames resized to 1280x720 (``cv2.INTER_LINEAR``; canvas 768x1280) and 320x240
(``INTER_AREA``; 256x320), the preset ``full`` at N = 256: per variant the compiled features
program (3 chunks of 32 frames) and the compiled scan over them, the boxes' hashes (the same bits
is the claim), and the median ms a frame of features + scan over ``--rounds`` rounds that call
both variants, alternating their order.

    .venv/bin/python experiments/ab_canvas.py [--rounds 9] [--sizes 640x360 ...] [--name NAME]

Writes experiments/results/ab_canvas[.NAME].{md,json}.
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

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _machine  # noqa: E402
import _scan_ab  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def _variant(cfg, prm, frames, box, pad: bool):
    import jax
    import jax.numpy as jnp

    from jaxsal import kernel, tracker

    k = kernel.build(cfg, frames.shape[1:3], pad=pad)
    feats_p = jax.jit(k.features)
    init = jax.jit(k.init)
    scan = jax.jit(k.scan)
    key = jax.random.key(0)
    c = _scan_ab.CHUNK
    chunks = [jnp.asarray(frames[1 + c * i:1 + c * (i + 1)]) for i in range(_scan_ab.CHUNKS)]
    keys = [tracker.frame_keys(key, 1 + c * i, c) for i in range(_scan_ab.CHUNKS)]
    t0 = time.perf_counter()
    first = jax.tree_util.tree_map(lambda a: a[0], feats_p(prm, jnp.asarray(frames[:1]), k.intensity(jnp.asarray(frames[1]))))
    state0 = init(jax.random.fold_in(key, 0), prm, first, jnp.asarray(box, jnp.float32))
    f = feats_p(prm, chunks[0], state0.prev_intensity)
    jax.block_until_ready(scan(keys[0], prm, state0, f))
    compile_s = time.perf_counter() - t0

    def run():
        state, boxes = state0, []
        for i in range(_scan_ab.CHUNKS):
            f = feats_p(prm, chunks[i], state.prev_intensity)
            state, info = scan(keys[i], prm, state, f)
            boxes.append(np.asarray(info.box))
        return np.concatenate(boxes)

    return run, compile_s, f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--sizes", nargs="+", default=["640x360", "1280x720", "320x240"])
    ap.add_argument("--name", help="suffix of the result files (default: none)")
    args = ap.parse_args()
    import jax

    from jaxsal import kernel, presets
    from jaxsal.params import check_params

    info = {"cpu": _machine.cpu(), "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__,
            "commit": _machine.source(), "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "load_start": round(os.getloadavg()[0], 2)}
    seq, frames = _scan_ab.load()
    cfg, prm = presets.preset("full", n_particles=256)
    prm = check_params(prm)
    rows = {}
    for size in args.sizes:
        w, h = map(int, size.split("x"))
        interp = None if (h, w) == frames.shape[1:3] else cv2.INTER_AREA if w < frames.shape[2] else cv2.INTER_LINEAR
        fr, box = frames, np.asarray(seq.init_box, np.float64)
        if interp is not None:
            sx, sy = w / frames.shape[2], h / frames.shape[1]
            fr = np.stack([cv2.resize(f, (w, h), interpolation=interp) for f in frames])
            box = box * np.array([sx, sy, sx, sy])
        runs, compile_s, shapes = {}, {}, {}
        for name, pad in (("canvas", True), ("exact", False)):
            runs[name], compile_s[name], f = _variant(cfg, prm, fr, box, pad)
            shapes[name] = {"bins": list(f.bins.shape[1:]), "saliency": list(f.saliency.shape[2:])}
        sha = {n: hashlib.sha1(r().tobytes()).hexdigest()[:16] for n, r in runs.items()}
        ts = {n: [] for n in runs}
        for r in range(args.rounds):
            for n in (list(runs) if r % 2 == 0 else list(runs)[::-1]):
                t0 = time.perf_counter()
                runs[n]()
                ts[n].append((time.perf_counter() - t0) / _scan_ab.FRAMES)
        med = {n: 1e3 * float(np.median(v)) for n, v in ts.items()}
        rows[size] = {"ms_per_frame": med, "canvas_over_exact": med["canvas"] / med["exact"], "compile_s": compile_s,
                      "shapes": shapes, "boxes_sha1": sha, "boxes_equal": len(set(sha.values())) == 1,
                      "canvas": [list(x) for x in kernel.canvas(cfg, (h, w))],
                      "times_ms": {n: [1e3 * x for x in v] for n, v in ts.items()}}
        print(size, {n: round(v, 3) for n, v in med.items()}, f"{rows[size]['canvas_over_exact']:.3f}", sha, flush=True)
    info["load_end"] = round(os.getloadavg()[0], 2)
    res = {"machine": info, "rounds": args.rounds, "rows": rows}
    stem = "ab_canvas" + (f".{args.name}" if args.name else "")
    (OUT / f"{stem}.json").write_text(json.dumps(res, indent=2) + "\n")
    lines = ["# The canvases' cost a frame (issue 15)", "",
             f"`python experiments/ab_canvas.py {' '.join(sys.argv[1:])}` on {info['cpu']}, {info['cores']} CPUs, Python "
             f"{info['python']}, jax {info['jax']}, source {info['commit']}, {info['date']}; load average "
             f"{info['load_start']} at the start, {info['load_end']} at the end.", "",
             "`full`, N = 256, DragonBaby's frames 1-96 (resized for the other sizes) in 3 chunks of 32: the features "
             "program and the scan per chunk, median ms a frame over the rounds (both variants each round, in "
             "alternating order); compile: the first chunk's programs and init.", "",
             "| frames | maps (colour, saliency) exact | on canvases | ms/frame exact | ms/frame canvas | canvas / exact "
             "| compile s exact | canvas | boxes |",
             "|---|---|---|---|---|---|---|---|---|"]
    for size, r in rows.items():
        sh = r["shapes"]
        lines.append(f"| {size} | {'x'.join(map(str, sh['exact']['bins']))}, {'x'.join(map(str, sh['exact']['saliency']))} "
                     f"| {'x'.join(map(str, sh['canvas']['bins']))}, {'x'.join(map(str, sh['canvas']['saliency']))} "
                     f"| {r['ms_per_frame']['exact']:.3f} | {r['ms_per_frame']['canvas']:.3f} | {r['canvas_over_exact']:.3f} "
                     f"| {r['compile_s']['exact']:.1f} | {r['compile_s']['canvas']:.1f} "
                     f"| {'bit for bit the same' if r['boxes_equal'] else 'DIFFER'} |")
    (OUT / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT / stem}.md")


if __name__ == "__main__":
    main()
