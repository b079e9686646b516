"""Where the default tracker's frame goes (issue 15): per-part cost by ablation, per frame size.

For each frame size (DragonBaby's 640x360 frames, and the same frames resized
to 320x240 and 1280x720 with ``cv2.INTER_AREA`` / ``INTER_LINEAR``, boxes
scaled alike), the public kernel (:func:`jaxsal.kernel.build`) of the default
``full`` preset and of variants with one part switched off:

* ``features``: ``jax.jit(kernel.features)`` on a chunk of T frames, per frame;
* ``step``: ``jax.jit(kernel.scan)`` over the same T frames' precomputed
  features, per frame;
* where OpenCV's contrib trackers are installed (the peers' environment),
  OpenCV CSRT's ``update`` on the same frames in the same run, for the ratio
  the issue asks for (jaxsal FPS / CSRT FPS).

The ablation variants run at 640x360 (``--variant-sizes``); the other sizes
run ``full`` and the colour preset.

All variants of a size are compiled first and then timed interleaved: each of
``--repeats`` rounds calls every variant once (features, then steps), in a
rotating order, so that this machine's drift (±30 % within minutes) hits all
alike. Times are medians over the rounds after a warm-up call; compile time
is apart. A part's cost is the paired difference, per round, of ``full``'s
step time and the step time without the part, median over the rounds (parts
interact a little: e.g. without the ASVM its 12 learning boxes are not scored
either, which is part of the ASVM's cost).

    experiments/peers/.venv/bin/python experiments/profile_step.py [--sizes 640x360] [--repeats 15]

Writes experiments/results/profile_step.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA
import cv2
import jax
import jax.numpy as jnp
import numpy as np

from jaxsal import datasets, kernel, presets, xla_flags

ROOT = Path(__file__).resolve().parents[1]
OTB = ROOT.parent / "shared" / "data" / "otb"
OUT = Path(__file__).resolve().parent / "results"

VARIANTS = {
    "full": {},
    "no ASVM": dict(svm_budget=0),
    "no re-detection": dict(redetect_candidates=0),
    "no template": dict(cf_size=0),
    "no surround (contrast)": dict(surround=0.0),
    "no ring": dict(ring=0.0),
    "colour preset": None,  # preset "color" at the same N
    "full N=64": dict(n_particles=64),
    "full N=1024": dict(n_particles=1024),
}


def load(size: tuple[int, int] | None, n_frames: int):
    seq = datasets.load_sequence(OTB / "DragonBaby")
    frames = np.asarray(datasets.load_frames(seq)[:n_frames])
    box = np.asarray(seq.init_box, np.float32)
    if size is None:
        return frames, box
    w, h = size
    sx, sy = w / frames.shape[2], h / frames.shape[1]
    interp = cv2.INTER_AREA if sx < 1 else cv2.INTER_LINEAR
    out = np.stack([cv2.resize(f, (w, h), interpolation=interp) for f in frames])
    return out, box * np.array([sx, sy, sx, sy], np.float32)


def prepare(frames, box, cfg, prm):
    """Compile one variant: ``(features call, step call, compile seconds of each)``; each call runs the
    whole chunk (the features of its T frames; the steps over T - 1 of them under ``kernel.scan``)."""
    hw = frames.shape[1:3]
    k = kernel.build(cfg, hw)
    dev = jax.device_put(frames)
    t0 = time.perf_counter()
    fj = jax.jit(k.features).lower(prm, dev).compile()
    t1 = time.perf_counter()
    feats = fj(prm, dev)
    first = jax.tree_util.tree_map(lambda a: a[0], feats)
    rest = jax.tree_util.tree_map(lambda a: a[1:], feats)
    state = jax.jit(k.init)(jax.random.key(0), prm, first, jnp.asarray(box))
    keys = jax.random.split(jax.random.key(1), frames.shape[0] - 1)
    t2 = time.perf_counter()
    sj = jax.jit(k.scan).lower(keys, prm, state, rest).compile()
    t3 = time.perf_counter()
    jax.block_until_ready((fj(prm, dev), sj(keys, prm, state, rest)))  # warm-up
    return (lambda: fj(prm, dev)), (lambda: sj(keys, prm, state, rest)), t1 - t0, t3 - t2


def profile_interleaved(frames, box, variants: dict, repeats: int) -> dict:
    """Per-frame times of several variants, timed round by round (every round calls every variant once,
    in a rotating order), so that the machine's drift hits all alike. Returns ``{name: row}`` with the
    medians and the per-round step times (for paired differences)."""
    t = frames.shape[0]
    progs = {name: prepare(frames, box, cfg, prm) for name, (cfg, prm) in variants.items()}
    names = list(progs)
    feat_t = {n: [] for n in names}
    step_t = {n: [] for n in names}
    for r in range(repeats):
        order = names[r % len(names):] + names[:r % len(names)]
        for n in order:
            f, sc, _, _ = progs[n]
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            t1 = time.perf_counter()
            jax.block_until_ready(sc())
            t2 = time.perf_counter()
            feat_t[n].append(1e3 * (t1 - t0) / t)
            step_t[n].append(1e3 * (t2 - t1) / (t - 1))
    return {n: dict(features_ms=float(np.median(feat_t[n])), step_ms=float(np.median(step_t[n])),
                    features_compile_s=progs[n][2], step_compile_s=progs[n][3], step_rounds_ms=step_t[n],
                    features_rounds_ms=feat_t[n]) for n in names}


def time_csrt(frames, box, repeats: int):
    """Median seconds per ``update`` of OpenCV CSRT over the frames (BGR), ``None`` without contrib."""
    if not hasattr(cv2, "TrackerCSRT_create"):
        return None
    bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames]
    x, y, w, h = (float(v) for v in box)
    per = []
    for _ in range(max(1, repeats // 2)):
        t = cv2.TrackerCSRT_create()
        t.init(bgr[0], (int(round(x - 1)), int(round(y - 1)), int(round(w)), int(round(h))))
        for f in bgr[1:]:
            t0 = time.perf_counter()
            t.update(f)
            per.append(time.perf_counter() - t0)
    return float(np.median(per))


def machine() -> dict:
    cpu = _machine.cpu()
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "src"], cwd=ROOT, capture_output=True, text=True).stdout.strip())
    return dict(cpu=cpu, cores=os.cpu_count(), python=platform.python_version(), jax=jax.__version__, numpy=np.__version__,
                git=rev + ("+dirty" if dirty else ""), load_start=os.getloadavg())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=["320x240", "640x360", "1280x720"])
    ap.add_argument("--frames", type=int, default=33)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--variant-sizes", nargs="+", default=["640x360"], help="sizes that run every variant (the rest: full, colour)")
    ap.add_argument("--out", type=Path, default=OUT / "profile_step")
    ap.add_argument("--xla-default", action="store_true",
                    help="JAX's defaults: no jaxsal.xla_flags.apply() / unroll_threefry() (the jaxsal command makes both)")
    a = ap.parse_args()
    if not a.xla_default:  # as the jaxsal command does, before JAX starts its backend (the first computation)
        xla_flags.apply()
        xla_flags.unroll_threefry()
    info = machine()
    info["xla"] = ("JAX's defaults (`--xla-default`)" if a.xla_default else
                   f"`XLA_FLAGS={os.environ.get('XLA_FLAGS', '')}` and `xla_flags.unroll_threefry()`, as the `jaxsal` command")
    t_start = time.time()
    rows = []
    for size in a.sizes:
        w, h = (int(v) for v in size.split("x"))
        frames, box = load(None if (w, h) == (640, 360) else (w, h), a.frames)
        csrt = time_csrt(frames, box, a.repeats)
        if csrt is not None:
            rows.append(dict(size=size, variant="OpenCV CSRT", features_ms=0.0, step_ms=1e3 * csrt, features_compile_s=0.0,
                             step_compile_s=0.0, load=os.getloadavg()[0]))
            print(f"{size} OpenCV CSRT update {1e3 * csrt:.2f} ms", flush=True)
        names = a.variants if size in a.variant_sizes else [v for v in a.variants if v in ("full", "colour preset")]
        variants = {}
        for name in names:
            over = VARIANTS[name]
            variants[name] = presets.preset("color", n_particles=256) if over is None else presets.preset("full", **over)
        for name, r in profile_interleaved(frames, box, variants, a.repeats).items():
            r.update(size=size, variant=name, load=os.getloadavg()[0])
            rows.append(r)
            print(f"{size} {name:24s} features {r['features_ms']:6.2f} ms  step {r['step_ms']:6.2f} ms  "
                  f"(compile {r['features_compile_s']:.1f} + {r['step_compile_s']:.1f} s)  load {r['load']:.2f}", flush=True)
    info.update(opencv=cv2.__version__, load_end=os.getloadavg(), seconds=time.time() - t_start,
                date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"))
    res = dict(machine=info, frames=a.frames, repeats=a.repeats, rows=rows)
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    write_md(res, a.out.with_suffix(".md"))
    print("wrote", a.out.with_suffix(".md"))


def write_md(res, path: Path):
    m = res["machine"]
    lines = [
        "# Where the default tracker's frame goes (issue 15)", "",
        "Reproduce: `experiments/peers/.venv/bin/python experiments/profile_step.py` (the peers' environment has OpenCV's CSRT; with `.venv` the CSRT rows are left out)", "",
        f"{m['date']}: {m['cpu']}, {m['cores']} cores; Python {m['python']}, JAX {m['jax']}, NumPy {m['numpy']}; source {m['git']}. "
        f"Load average at start {[round(v, 2) for v in m['load_start']]}, at end {[round(v, 2) for v in m['load_end']]}; {m['seconds']:.0f} s. "
        f"XLA: {m.get('xla', 'JAX defaults (before 2026-12-21 the script set no flags)')}.", "",
        f"DragonBaby's first {res['frames']} frames (resized for the other sizes), preset `full` at N = 256 unless named; "
        f"`features` = jitted `kernel.features` on the chunk, `step` = jitted `kernel.scan` over the chunk's precomputed features; "
        f"the variants of a size compiled first, then timed interleaved in {res['repeats']} rounds (each round calls every "
        f"variant once, rotating order); medians over the rounds after a warm-up, per frame. *Part* = full's step minus "
        f"the variant's step in the same round, median over the rounds. "
        f"OpenCV {m.get('opencv')} CSRT: median `update` time over the same frames (its row's step column; no features).", "",
    ]
    for size in dict.fromkeys(r["size"] for r in res["rows"]):
        rows = [r for r in res["rows"] if r["size"] == size]
        full = next((r for r in rows if r["variant"] == "full"), None)
        csrt = next((r for r in rows if r["variant"] == "OpenCV CSRT"), None)
        if full is not None and csrt is not None:
            ratio = csrt["step_ms"] / (full["features_ms"] + full["step_ms"])
            lines += [f"`full` / CSRT frame rate in this run: **{ratio:.2f}x** (target >= 10x).", ""]
        lines += [f"## {size}", "", "| variant | features ms/frame | step ms/frame | frame ms | FPS | part (step) ms | compile s (features + step) |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            part = ""
            if full is not None and r["variant"] != "full" and not r["variant"].startswith(("full N", "colour", "OpenCV")):
                # paired: the same round's full minus this variant, median over the rounds
                part = f"{np.median(np.subtract(full['step_rounds_ms'], r['step_rounds_ms'])):.2f}"
            tot = r["features_ms"] + r["step_ms"]
            lines.append(f"| {r['variant']} | {r['features_ms']:.2f} | {r['step_ms']:.2f} | {tot:.2f} | {1e3 / tot:.0f} | {part} | "
                         f"{r['features_compile_s']:.1f} + {r['step_compile_s']:.1f} |")
        lines.append("")
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
