"""Benchmark of the whole tracker (GitHub issue 3): steady-state FPS and compile time of ``track``.

On a real 640x360 OTB sequence (DragonBaby, 113 frames), per DESIGN.md
("Measuring": medians after a warm-up, compile apart, a ratio against a
baseline run in the same script):

* JAX: :func:`jaxsal.runner.run_sequence` (``fps`` = steady-state frames per
  second over frames 1..T-1, chunk by chunk; ``compile_seconds`` = warm-up
  beyond its steady share) for ``likelihood="fused"`` with N in {64, 256, 1024},
  ``"color"`` and ``"saliency"`` at N = 256, and the speed knobs
  ``color_long_side=320`` and ``grid=16``; cross-checked by timing whole
  second-and-later calls of :func:`jaxsal.tracker.track` (median of 5, which
  includes init, host->device copies and the output concatenation).
* the first-call compile time of ``track`` for N = 256 measured in a fresh
  Python process (in-process caches hide it).
* a rough profile of the JAX frame from the public kernel
  (:func:`jaxsal.kernel.build`): its ``features`` (bin map + saliency) per
  frame, its ``step`` alone under its ``scan``, and the histogram parts.
* NumPy: the plain-NumPy reference of the tracker in ``tests/reference.py``
  (which ``tests/test_reference.py`` checks ``kernel.step`` against), written
  as a MATLAB implementation would be: vectorised within a box, a Python loop
  over particles, ``np.fft`` (full complex FFTs, as MATLAB's ``fft2``), for one
  step of the default ``TrackerConfig`` / ``TrackerParams`` (``fused``) and the
  per-frame features (full-frame HSI bin map, the three PFT maps at the working
  size). Validated against JAX on the same frames with the JAX random draws,
  then timed per frame; ratio = NumPy / JAX in the same run.

Targets (issue 3, this 2-core CPU): N = 256 >= 300 FPS steady state, >= 50x
the NumPy step, first compile <= 30 s.

    /work/main/.venv/bin/python experiments/bench_tracker.py [--quick]

Writes experiments/results/bench_tracker.{md,json} (``--quick``: a smoke test
with few repeats, fewer configurations and the first 65 frames, written to
/tmp instead).
"""

from __future__ import annotations

import os

import _machine  # experiments/_machine.py: the CPU and its ISA

# NumPy's small matrix products (the PFT smoothing) run on OpenBLAS; its default
# threads on the oversubscribed 2 cores made them ~400x slower in
# bench_features. One thread is the fast, fair setting; XLA does not use it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import functools  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import jaxlib  # noqa: E402
import numpy as np  # noqa: E402
from jax import lax  # noqa: E402

from jaxsal import appearance, datasets, kernel, presets, xla_flags  # noqa: E402
from jaxsal.color import hsi_bin_indices, rgb_to_hsi  # noqa: E402
from jaxsal.config import TrackerConfig  # noqa: E402
from jaxsal.histogram import bhattacharyya, box_histograms, saliency_bin_indices  # noqa: E402
from jaxsal.params import TrackerParams  # noqa: E402
from jaxsal.runner import run_sequence  # noqa: E402
from jaxsal.saliency import downsample, fuse, saliency_components, working_factor  # noqa: E402
from jaxsal.tracker import track  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import reference as R  # noqa: E402  (tests/reference.py: the NumPy reference the tests check the kernel against)

OTB = ROOT.parent / "shared" / "data" / "otb"
OUT = Path(__file__).resolve().parent / "results"
SEQ = "DragonBaby"  # 640x360, 113 frames
SEED = 0
TARGET_FPS, TARGET_RATIO, TARGET_COMPILE_S = 300.0, 50.0, 30.0

# (label, TrackerConfig kwargs); the first is the reference configuration.
CONFIGS = [
    ("fused N=256", dict(n_particles=256)),
    ("fused N=64", dict(n_particles=64)),
    ("fused N=1024", dict(n_particles=1024)),
    ("color N=256", dict(n_particles=256, likelihood="color")),
    ("saliency N=256", dict(n_particles=256, likelihood="saliency")),
    ("fused N=256 color_long_side=320", dict(n_particles=256, color_long_side=320)),
    ("fused N=256 grid=16", dict(n_particles=256, grid=16)),
    ("fused N=256 color_long_side=320 grid=16", dict(n_particles=256, color_long_side=320, grid=16)),
    # the default tracker since 0.2 (issue 15 measures it): the `full` preset's config and parameters
    ("full N=256 (default)", dict(preset="full", n_particles=256)),
    ("full N=64", dict(preset="full", n_particles=64)),
    ("full N=1024", dict(preset="full", n_particles=1024)),
]
DEFAULT_LABEL = "full N=256 (default)"
TARGET15_FPS = 500.0  # issue 15: the default tracker at N = 256 on 640x360
NUMPY_NS = (64, 256, 1024)
QUICK_CONFIGS, QUICK_NUMPY_NS, QUICK_FRAMES = 2, (64, 256), 65  # --quick: the first two configs, 2 chunks


def stats(ts) -> dict:
    ts = np.asarray(ts, np.float64)
    return {"median_s": float(np.median(ts)), "p90_s": float(np.percentile(ts, 90)), "min_s": float(ts.min()),
            "n": int(ts.size)}


# =============================================================== the public kernel
@functools.cache
def programs(cfg: TrackerConfig, hw: tuple[int, int]):
    """``kernel.build(cfg, hw, pad=False)`` and its jitted ``features``, ``init``, ``step``, ``intensity``, ``scan``:
    maps of exactly the frame's size, which the NumPy reference reads (the default canvases give the same
    results and cost, experiments/ab_canvas.md; ``track`` below runs on them)."""
    k = kernel.build(cfg, hw, pad=False)
    return k, jax.jit(k.features), jax.jit(k.init), jax.jit(k.step), jax.jit(k.intensity), jax.jit(k.scan)


def jax_start(frames, box, cfg, prm, n_feature_frames):
    """Features of ``frames[:n]`` (frame 0's motion against frame 1, as ``tracker.init`` with
    ``next_frame``) and the kernel's initial state on frame 0."""
    hw = tuple(frames.shape[1:3])
    _, features, init, _, intensity, _ = programs(cfg, hw)
    prm_a = prm.as_arrays()
    fr = jnp.asarray(frames[:n_feature_frames])
    feats = features(prm_a, fr, intensity(fr[1]))
    state = init(jax.random.key(SEED), prm_a, at(feats, 0), jnp.asarray(box, jnp.float32))
    return feats, state


def at(tree, t):
    return jax.tree_util.tree_map(lambda a: a[t], tree)


def tonp(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


def np_draws(rng, n) -> R.Draws:
    """The random numbers of one NumPy step, drawn by NumPy (for timing; validation uses JAX's)."""
    return R.Draws(rng.standard_normal((n, 2), np.float32), rng.standard_normal((n, 1), np.float32),
                   rng.standard_normal((n, 2), np.float32), float(rng.random()))


# =============================================================== validation
def jax_histograms(cfg, prm, hw, feats, boxes, color_model):
    """The particles' colour and saliency histograms and the ring BC from the public kernels
    (jaxsal.histogram, jaxsal.saliency), for the profile."""
    kc = 1 if cfg.color_long_side <= 0 else working_factor(*hw, cfg.color_long_side)
    ks = working_factor(*hw, cfg.long_side)
    fused = fuse(feats.saliency, jnp.stack([prm.w_color, prm.w_intensity, prm.w_motion]))
    sbins = saliency_bin_indices(fused, cfg.saliency_bins)
    hc = box_histograms(feats.bins, boxes / kc, n_bins=cfg.n_color, grid=cfg.grid)
    hs = box_histograms(sbins, boxes / ks, n_bins=cfg.saliency_bins, grid=cfg.saliency_grid)
    if cfg.ring:
        ring = bhattacharyya(box_histograms(feats.bins, boxes / kc, n_bins=cfg.n_color, grid=cfg.grid,
                                            ring=cfg.ring), color_model[None])
    else:
        ring = jnp.zeros(boxes.shape[:1], jnp.float32)
    return hc, hs, ring


def validate(frames, box, cfg, prm, n_steps=4) -> dict:
    """JAX vs the NumPy reference on frames 1..n_steps, each step from the same (JAX) state with the same
    random draws (the reference reproduces ``kernel.step``'s key split)."""
    cfg = cfg.replace(record_particles=True)
    prm_a = prm.as_arrays()
    hw = tuple(frames.shape[1:3])
    _, _, _, step, _, _ = programs(cfg, hw)
    feats, state = jax_start(frames, box, cfg, prm, n_steps + 1)
    ref = R.Reference(cfg, prm, hw)
    box_features = jax.jit(appearance.box_features, static_argnums=0)
    key = jax.random.key(SEED)
    agg: dict = {}

    def upd(name, v):
        agg[name] = max(agg.get(name, 0.0), float(v))

    n_hist = n_hist_diff = n_bins_px = n_bins_diff = 0
    resampled, ambiguous = [], 0
    for t in range(1, n_steps + 1):
        kt = jax.random.fold_in(key, t)
        draws = R.step_draws(kt, cfg.n_particles)
        f_t = at(feats, t)
        jstate, jinfo = (tonp(a) for a in step(kt, prm_a, state, f_t))
        s0, fj = tonp(state), tonp(f_t)
        # features: NumPy vs JAX
        fn = R.frame_features(cfg, prm, frames[t], s0.prev_intensity)
        n_bins_px += fn.bins.size
        n_bins_diff += int((fn.bins != fj.bins).sum())
        upd("saliency_maps_max_abs", np.abs(fn.saliency - fj.saliency).max())
        upd("intensity_max_abs", np.abs(fn.intensity - fj.intensity).max())
        # the step, on JAX's features (isolates the step maths) ...
        r = ref.step(s0, fj, draws)
        resampled.append(bool(r.extra["resampled"]))
        ambiguous += int(r.extra["ambiguous"].sum())
        maps = appearance.frame_maps(cfg, prm_a, f_t, hw)
        bf = tonp(box_features(cfg, maps, jnp.asarray(r.info["particles"])))
        pf = r.extra["particle_features"]
        dc = np.abs(bf.color - pf.color).max(axis=1)
        ds = np.abs(bf.saliency - pf.saliency).max(axis=1)
        n_hist += 2 * len(dc)
        n_hist_diff += int((dc > 1e-5).sum() + (ds > 1e-5).sum())
        upd("hist_color_max_abs", dc.max())
        upd("hist_saliency_max_abs", ds.max())
        if cfg.ring:
            rj = np.asarray(bhattacharyya(bf.ring, s0.models.color[None]))
            upd("ring_bc_max_abs", np.abs(rj - R.bc(pf.ring, s0.models.color)).max())
        wj, wn = jinfo.particle_weights, r.info["particle_weights"]
        upd("weights_max_abs", np.abs(wj - wn).max())
        upd("weights_max_rel_to_max_weight", np.abs(wj - wn).max() / wj.max())
        upd("estimate_box_max_abs_px", np.abs(jinfo.box - r.info["box"]).max())
        for name in ("ess", "alpha", "confidence", "rho_color"):
            upd(f"{name}_max_abs", abs(float(getattr(jinfo, name)) - r.info[name]))
        upd("color_model_max_abs", np.abs(jstate.models.color - r.state.models.color).max())
        upd("saliency_model_max_abs", np.abs(jstate.models.saliency - r.state.models.saliency).max())
        upd("particles_after_step_max_abs", np.abs(jstate.particles - r.state.particles).max())
        if bool(jinfo.updated) != r.info["updated"]:
            agg["updated_mismatch"] = agg.get("updated_mismatch", 0) + 1
        # ... and end to end, on NumPy's own features
        e = ref.step(s0, fn, draws)
        upd("end_to_end_estimate_box_max_abs_px", np.abs(jinfo.box - e.info["box"]).max())
        upd("end_to_end_confidence_max_abs", abs(float(jinfo.confidence) - e.info["confidence"]))
        state = jax.tree_util.tree_map(jnp.asarray, jstate)
    agg.update({"steps": n_steps, "histograms_compared": n_hist, "histograms_differing_gt_1e-5": n_hist_diff,
                "bin_map_pixels_compared": n_bins_px, "bin_map_pixels_differing": n_bins_diff,
                "resampled": resampled, "particles_with_a_sample_on_a_pixel_edge": ambiguous})
    return agg


# =============================================================== timing
def time_numpy(frames, box, cfg, prm, n_warm, n_timed) -> dict:
    """The NumPy reference from the JAX init state; per-frame features and step times."""
    ref = R.Reference(cfg, prm, frames.shape[1:3])
    _, state = jax_start(frames, box, cfg, prm, 2)
    state = tonp(state)
    rng = np.random.default_rng(SEED)
    tf, ts = [], []
    boxes = []
    for t in range(1, 1 + n_warm + n_timed):
        t0 = time.perf_counter()
        feats = R.frame_features(cfg, prm, frames[t], state.prev_intensity)
        t1 = time.perf_counter()
        out = ref.step(state, feats, np_draws(rng, cfg.n_particles))
        t2 = time.perf_counter()
        state = out.state
        boxes.append(out.info["box"])
        if t > n_warm:
            tf.append(t1 - t0)
            ts.append(t2 - t1)
    tf, ts = np.asarray(tf), np.asarray(ts)
    return {"features": stats(tf), "step": stats(ts), "frame": stats(tf + ts), "warmup_frames": n_warm,
            "last_box": np.asarray(boxes[-1]).tolist()}


def config_and_params(kw: dict, prm: TrackerParams) -> tuple[TrackerConfig, TrackerParams]:
    """A row's configuration: ``preset=NAME`` gives that preset's config and parameters, else
    ``TrackerConfig(**kw)`` with ``prm``."""
    kw = dict(kw)
    name = kw.pop("preset", None)
    return presets.preset(name, **kw) if name else (TrackerConfig(**kw), prm)


def time_jax(frames, box, configs, prm, rounds) -> dict:
    """All configurations: one warm-up ``run_sequence`` each (compile), then ``rounds`` rounds, each
    running every configuration once through ``run_sequence`` and once as a whole ``track`` call, so that
    a change of the machine's load during the script hits every configuration alike."""
    key = jax.random.key(SEED)
    t_frames = frames.shape[0] - 1
    out, cfgs, prms = {}, {}, {}
    for label, kw in configs:
        cfgs[label], prms[label] = config_and_params(kw, prm)
        r0 = run_sequence(key, cfgs[label], prms[label], frames, box)  # warm-up compile + one timed run
        out[label] = {"compile_in_process_s": r0.compile_seconds, "fps_first_run": r0.fps, "fps_runs": [],
                      "chunk_ms": [], "track_s": [], "final_box": np.asarray(r0.boxes[-1]).tolist(),
                      "boxes": np.asarray(r0.boxes).tolist()}
        print(f"  compiled {label}: {r0.compile_seconds:.1f} s", flush=True)
    loads = []
    for _ in range(rounds):
        loads.append(round(os.getloadavg()[0], 2))
        for label, cfg in cfgs.items():
            rec = out[label]
            r = run_sequence(key, cfg, prms[label], frames, box, warmup=False)
            rec["fps_runs"].append(r.fps)
            rec["chunk_ms"].append(r.frame_times[1:] * 1e3)
            t0 = time.perf_counter()  # cross-check: a whole track() call (init + transfers + concatenation)
            jax.block_until_ready(track(key, cfg, prms[label], frames, box)[1])
            rec["track_s"].append(time.perf_counter() - t0)
    for rec in out.values():
        fps, chunk_ms, tt = rec["fps_runs"], np.concatenate(rec.pop("chunk_ms")), np.asarray(rec.pop("track_s"))
        rec.update({"fps_median": float(np.median(fps)), "fps_min": float(np.min(fps)), "fps_max": float(np.max(fps)),
                    "steady_ms_per_frame_median": float(np.median(chunk_ms)),
                    "steady_ms_per_frame_p90": float(np.percentile(chunk_ms, 90)),
                    "track_call": stats(tt), "track_call_fps": t_frames / float(np.median(tt)),
                    "track_call_ms_per_frame": float(np.median(tt)) / t_frames * 1e3, "round_start_load1": loads})
    return out


FRESH = r"""
import time, sys
t0 = time.perf_counter()
import jax, numpy as np
from jaxsal import datasets
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.presets import preset
from jaxsal.tracker import track
t_imp = time.perf_counter() - t0
seq = datasets.load_sequence(sys.argv[1]); frames = np.asarray(datasets.load_frames(seq))
n, name = int(sys.argv[2]), sys.argv[3]
cfg, prm = preset(name, n_particles=n) if name else (TrackerConfig(n_particles=n), TrackerParams())
key = jax.random.key(0)
ts = []
for _ in range(3):
    t0 = time.perf_counter(); jax.block_until_ready(track(key, cfg, prm, frames, seq.groundtruth[0])[1])
    ts.append(time.perf_counter() - t0)
print(f"{t_imp} {ts[0]} {min(ts[1:])}")
"""


def fresh_compile(n: int, preset_name: str = "") -> dict:
    """First-call compile of ``track`` in a fresh process (no persistent cache): ``TrackerConfig(n_particles=n)``,
    or the preset ``preset_name``."""
    out = subprocess.run([sys.executable, "-c", FRESH, str(OTB / SEQ), str(n), preset_name], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "JAX_COMPILATION_CACHE_DIR": ""})
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    t_imp, first, later = (float(v) for v in out.stdout.split()[-3:])
    return {"import_s": t_imp, "first_track_call_s": first, "later_track_call_s": later,
            "compile_s": first - later, "N": n, "preset": preset_name or None}


def jax_step_only(frames, box, cfg, prm, repeats) -> float:
    """ms per ``kernel.step`` alone (features precomputed): 32 steps under the kernel's ``scan``."""
    prm_a = prm.as_arrays()
    hw = tuple(frames.shape[1:3])
    _, features, _, _, _, scan = programs(cfg, hw)
    c = cfg.chunk
    _, state = jax_start(frames, box, cfg, prm, 2)
    feats = features(prm_a, jnp.asarray(frames[1:1 + c]), state.prev_intensity)
    keys = jax.random.split(jax.random.key(1), c)
    jax.block_until_ready(scan(keys, prm_a, state, feats))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(scan(keys, prm_a, state, feats))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) / c * 1e3


def profile(frames, box, cfg, prm, repeats) -> dict:
    """Where the JAX frame's time goes (N = cfg.n_particles), per frame, medians of ``repeats`` calls.

    The kernel's ``features`` and ``scan`` (the pieces ``track`` runs per chunk) and the public
    colour, saliency and histogram kernels for the parts."""
    prm_a = prm.as_arrays()
    hw = tuple(frames.shape[1:3])
    k, feats_fn, _, _, _, steps = programs(cfg, hw)
    c = cfg.chunk
    chunk = jnp.asarray(frames[1:1 + c])
    _, state = jax_start(frames, box, cfg, prm, 2)

    def bench(fn, *a):
        jax.block_until_ready(fn(*a))
        jax.block_until_ready(fn(*a))
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*a))
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    kc = appearance.color_factor(cfg, *hw)
    bins_fn = jax.jit(jax.vmap(lambda f: hsi_bin_indices(rgb_to_hsi(f if kc == 1 else downsample(f, kc)), cfg.color_bins)))
    sal_fn = jax.jit(lambda f, p, s: saliency_components(f, p, s, cfg.long_side))
    feats = feats_fn(prm_a, chunk, state.prev_intensity)
    keys = jax.random.split(jax.random.key(1), c)

    @jax.jit
    def whole(st, fr, ks):
        return k.scan(ks, prm_a, st, k.features(prm_a, fr, st.prev_intensity))

    boxes = jnp.concatenate([state.particles[:, :2], jnp.exp(state.particles[:, 2:])], axis=-1)

    def hist_scan(cfg_x):
        """The particles' histograms (+ ring BC) alone, under lax.scan over the chunk's 32 frames."""
        @jax.jit
        def fn(fs, bx):
            def body(cc, f):
                hc, hs, r = jax_histograms(cfg_x, prm_a, hw, f, bx + cc, state.models.color)
                return cc + 1e-3, hc[:, 0] + hs[:, 0] + r
            return lax.scan(body, jnp.float32(0), fs)
        return bench(fn, feats, boxes) / c * 1e3

    out = {
        "chunk_total_ms": bench(whole, state, chunk, keys) / c * 1e3,
        "features_ms": bench(feats_fn, prm_a, chunk, state.prev_intensity) / c * 1e3,
        "bin_map_ms": bench(bins_fn, chunk) / c * 1e3,
        "saliency_ms": bench(sal_fn, chunk, state.prev_intensity, prm_a.pft_sigma) / c * 1e3,
        "step_scan_ms": bench(steps, keys, prm_a, state, feats) / c * 1e3,
        "step_scan_ring0_ms": jax_step_only(frames, box, dataclasses.replace(cfg, ring=0), prm, repeats),
        "histograms_colour_saliency_ms": hist_scan(dataclasses.replace(cfg, ring=0)),
        "histograms_with_ring_ms": hist_scan(cfg),
    }
    out["ring_ms"] = out["histograms_with_ring_ms"] - out["histograms_colour_saliency_ms"]
    out["step_rest_ms"] = out["step_scan_ms"] - out["histograms_with_ring_ms"]
    return out


# =============================================================== report
def machine() -> dict:
    return {"cpu": _machine.cpu(), "cores": os.cpu_count(), "platform": platform.platform()}


def git_state() -> dict:
    run = lambda *a: subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()  # noqa: E731
    src = [f"src/jaxsal/{m}.py" for m in ("kernel", "appearance", "tracker", "particle", "histogram", "saliency", "color",
                                          "correlation", "runner")] + ["tests/reference.py"]
    return {"head": run("rev-parse", "--short", "HEAD"),
            "src_modified_in_tree": run("status", "--porcelain", "--", *src).splitlines(),
            "src_sha256_12": {k: hashlib.sha256((ROOT / k).read_bytes()).hexdigest()[:12] for k in src}}


def write_md(res: dict, path: Path):
    L = []
    a = L.append
    m, v = res["machine"], res["versions"]
    a("# Tracker benchmark (issues 3 and 15)\n")
    a("Reproduce (from /work/main):\n")
    a(f"    {res['command']}\n")
    la, lb = res["load_avg_start"], res["load_avg_end"]
    a(f"Generated {res['date_utc']}: {m['cpu']}, {m['cores']} cores ({m['platform']}); Python {v['python']}, "
      f"JAX {v['jax']}, jaxlib {v['jaxlib']} ({', '.join(res['jax_devices'])}), NumPy {v['numpy']}, "
      f"OpenCV {v['opencv']}. Load average (1, 5, 15 min) at start {la}, at end {lb}; whole script "
      f"{res['script_seconds']:.0f} s (the end figure includes this script's own ~1-2). Source at {res['git']['head']}"
      + (f" (uncommitted: {'; '.join(res['git']['src_modified_in_tree'])})" if res['git']['src_modified_in_tree'] else "")
      + ". NumPy with OPENBLAS_NUM_THREADS=1.\n")
    fl = res.get("xla_flags", "")
    a(f"XLA flags: `XLA_FLAGS={fl}` (`jaxsal.xla_flags.apply()`, and `unroll_threefry()` since 2026-12-21 15:00, as the `jaxsal` command does; "
      "bench_tracker.xla_default.md: the same at JAX's defaults, `--xla-default`).\n" if "xla_backend_extra_options" in fl
      else "XLA flags: JAX's defaults (`--xla-default`; bench_tracker.md runs with `jaxsal.xla_flags.apply()`).\n")
    if res["src_changed_during_run"]:
        a("**Warning:** tracked source files changed while this ran (other work in the tree); see the JSON's "
          "`git` / `git_end`.\n")
    if res["contended"]:
        a(f"**Contended (1-min load {la[0]:.1f} at start, {lb[0]:.1f} at end, on {m['cores']} cores):** the cores were shared with other "
          "work while this ran; every time below is wall-clock and inflated by that contention.\n")
    s = res["settings"]
    a(f"Data: {s['sequence']} (OTB), {s['T']} frames of {s['frame_hw'][1]}x{s['frame_hw'][0]} RGB via "
      f"`jaxsal.datasets.load_frames`, initial box {s['box_otb']} (OTB x,y,w,h). Default `TrackerParams()`; "
      f"`TrackerConfig(n_particles=N, ...)` otherwise default (G = 24, saliency grid 12, ring 1.6, long side 128, "
      f"chunk 32); the `full ...` rows: `presets.preset(\"full\", n_particles=N)`, the default tracker since 0.2 "
      f"(its config and parameters). Key `jax.random.key({SEED})`.\n")
    a("Timing: every configuration is compiled by a warm-up `run_sequence` call, then "
      f"{s['rounds']} rounds each run every configuration once (so a change of load hits all alike). *Steady FPS* "
      "is `run_sequence(...).fps` (frames 1..T-1 over their chunk times), median over the rounds (min-max shown); "
      "*ms/frame* median and p90 are over the per-frame times of those runs (each chunk's time spread over its "
      "frames, so the p90 is a chunk-level p90); *track() call* is the median of the rounds' whole `track` calls, "
      "divided by T-1 (includes init, host-to-device copy and output concatenation). *Compile (in-process)* is "
      "run_sequence's `compile_seconds` (later configs reuse some process-wide caches); the fresh-process figure "
      "is below. 1-min load at the start of each round: "
      f"{next(iter(res['jax'].values()))['round_start_load1']}.\n")
    N = res["numpy"]
    ref = res["jax"]["fused N=256"]
    a("## Targets (N = 256, mode fused)\n")
    a("| Target | Measured | |\n|---|---|---|")
    fc = res["fresh_compile"]
    ratio = res["ratios"]["256"]
    rows = [(f"steady state >= {TARGET_FPS:.0f} FPS", f"{ref['fps_median']:.1f} FPS "
             f"({ref['steady_ms_per_frame_median']:.2f} ms/frame)", ref["fps_median"] >= TARGET_FPS),
            (f">= {TARGET_RATIO:.0f}x the NumPy step", f"{ratio['ratio_frame']:.1f}x per frame (NumPy features + step "
             f"{N['256']['frame']['median_s']*1e3:.1f} ms vs JAX {ratio['jax_ms']:.2f} ms); {ratio['ratio_step']:.1f}x "
             f"step only ({N['256']['step']['median_s']*1e3:.1f} ms vs {ratio['jax_step_only_ms']:.2f} ms)",
             max(ratio["ratio_frame"], ratio["ratio_step"]) >= TARGET_RATIO),
            (f"first compile <= {TARGET_COMPILE_S:.0f} s (fresh process)", f"{fc['compile_s']:.1f} s "
             f"(first track call {fc['first_track_call_s']:.1f} s - later {fc['later_track_call_s']:.2f} s)",
             fc["compile_s"] <= TARGET_COMPILE_S)]
    for t, mv, ok in rows:
        a(f"| {t} | {mv} | {'met' if ok else '**not met**'} |")
    a("")
    if DEFAULT_LABEL in res["jax"]:
        d, fcf = res["jax"][DEFAULT_LABEL], res["fresh_compile_full"]
        a("## Targets of issue 15 (the default tracker: preset `full`, N = 256, 640x360)\n")
        a("| Target | Measured | |\n|---|---|---|")
        a(f"| >= {TARGET15_FPS:.0f} FPS on 640x360 | {d['fps_median']:.1f} FPS ({d['steady_ms_per_frame_median']:.2f} "
          f"ms/frame) | {'met' if d['fps_median'] >= TARGET15_FPS else '**not met**'} |")
        a(f"| first result on a new frame size <= 5 s | {fcf['compile_s']:.1f} s compile (first track call "
          f"{fcf['first_track_call_s']:.1f} s - later {fcf['later_track_call_s']:.2f} s; fresh process, no persistent "
          f"cache) | {'met' if fcf['first_track_call_s'] <= 5 else '**not met**'} |")
        a("\n(>= 10x OpenCV CSRT's FPS in the same run needs the contrib build: "
          "`experiments/profile_step.py` in `experiments/peers/.venv` measures it.)\n")
    a("## JAX `track`\n")
    a("| Configuration | steady FPS median (min-max) | ms/frame median | p90 | track() call FPS | track() ms/frame | "
      "compile in-process s |")
    a("|---|---|---|---|---|---|---|")
    for label, r in res["jax"].items():
        a(f"| {label} | {r['fps_median']:.1f} ({r['fps_min']:.1f}-{r['fps_max']:.1f}) | "
          f"{r['steady_ms_per_frame_median']:.2f} | {r['steady_ms_per_frame_p90']:.2f} | {r['track_call_fps']:.1f} | "
          f"{r['track_call_ms_per_frame']:.2f} | {r['compile_in_process_s']:.1f} |")
    a("")
    a(f"Fresh process, N = 256 fused: `import` {fc['import_s']:.1f} s; first `track` call on the {s['T']} frames "
      f"{fc['first_track_call_s']:.1f} s, best later call {fc['later_track_call_s']:.2f} s -> compile "
      f"**{fc['compile_s']:.1f} s**.\n")
    a("## NumPy baseline (fused, per-particle Python loop) vs JAX, same run\n")
    a("NumPy: `tests/reference.py` (the reference `tests/test_reference.py` checks `kernel.step` against): per "
      "frame, features (full-frame HSI bin map with np.arctan2, the three PFT maps with full complex np.fft.fft2 "
      "at 128x72, as MATLAB's fft2) and the step (propagate, clip, per particle: colour histogram, saliency "
      "histogram, ring histogram with np.bincount and their Bhattacharyya distances; then alpha, eq. 10, "
      "log-weights, estimate, its histograms and the model update, ESS, systematic resampling), started from the "
      "JAX init state, NumPy's own random draws. Medians over the timed frames after warm-up frames. *JAX step "
      "only*: `kernel.build(config, hw).scan` of 32 steps given precomputed features, median per step.\n")
    a("| N | NumPy frames timed | NumPy features ms | NumPy step ms | NumPy frame ms (p90) | JAX steady ms/frame | "
      "JAX step only ms | ratio frame (NumPy frame / JAX steady frame) | ratio step only (NumPy step / JAX step) |")
    a("|---|---|---|---|---|---|---|---|---|")
    for n in N:
        r, q = N[n], res["ratios"][n]
        a(f"| {n} | {r['frame']['n']} (+{r['warmup_frames']} warm-up) | {r['features']['median_s']*1e3:.1f} | "
          f"{r['step']['median_s']*1e3:.1f} | {r['frame']['median_s']*1e3:.1f} ({r['frame']['p90_s']*1e3:.1f}) | "
          f"{q['jax_ms']:.2f} | {q['jax_step_only_ms']:.2f} | {q['ratio_frame']:.1f}x | {q['ratio_step']:.1f}x |")
    a("")
    val = res["validation"]
    a(f"## Validation (N = 256 fused, frames 1..{val['steps']}, each step from the same JAX state; the NumPy "
      "reference fed the JAX random draws of `kernel.step`: eq. 2's normals and the resampling uniform)\n")
    a("| Quantity | max abs difference |\n|---|---|")
    for k_ in ("hist_color_max_abs", "hist_saliency_max_abs", "ring_bc_max_abs", "weights_max_abs",
               "weights_max_rel_to_max_weight", "estimate_box_max_abs_px", "ess_max_abs", "alpha_max_abs",
               "confidence_max_abs", "rho_color_max_abs", "color_model_max_abs", "saliency_model_max_abs",
               "particles_after_step_max_abs", "saliency_maps_max_abs", "intensity_max_abs",
               "end_to_end_estimate_box_max_abs_px", "end_to_end_confidence_max_abs"):
        a(f"| {k_} | {val[k_]:.2e} |")
    a("")
    a(f"Histograms differing by > 1e-5: {val['histograms_differing_gt_1e-5']} of {val['histograms_compared']} "
      f"(a sample within float32 round-off of a pixel edge may read the neighbouring pixel; the reference found "
      f"{val['particles_with_a_sample_on_a_pixel_edge']} particle boxes with such a sample). Bin map: "
      f"{val['bin_map_pixels_differing']} of "
      f"{val['bin_map_pixels_compared']} pixels differ (JAX's polynomial arctan2 vs np.arctan2 at bin edges). "
      f"Resampled at steps: {val['resampled']}. The rows above the saliency maps use JAX's features in the "
      "NumPy step; *end_to_end* uses NumPy's own features.\n")
    p = res["profile"]
    a("## Where the JAX time goes (N = 256 fused, per frame, medians)\n")
    a("| Part | ms/frame |\n|---|---|")
    for k_, lbl in (("chunk_total_ms", "whole chunk (features + 32 scanned steps) / 32"),
                    ("features_ms", "the kernel's `features` (vmapped over the 32-frame chunk)"),
                    ("bin_map_ms", "&emsp;of which: HSI bin map of the full frame"),
                    ("saliency_ms", "&emsp;of which: the three PFT maps (`saliency_components`)"),
                    ("step_scan_ms", "the kernel's `step` alone, 32 steps under its `scan`"),
                    ("histograms_colour_saliency_ms", "&emsp;of which: colour + saliency histograms of the N "
                                                      "particles (alone, under the same scan)"),
                    ("ring_ms", "&emsp;of which: ring histograms + BC (colour + saliency + ring alone under the scan, "
                                "minus the row above)"),
                    ("step_rest_ms", "&emsp;rest of the step (propagate, eq. 10, estimate's histograms, update, "
                                     "resampling; by difference)"),
                    ("step_scan_ring0_ms", "the same with `ring=0` (ablation: no ring term)")):
        a(f"| {lbl} | {p[k_]:.2f} |")
    a("")
    if res.get("notes"):
        a("## Notes\n")
        for n_ in res["notes"]:
            a(f"* {n_}")
        a("")
    path.write_text("\n".join(L))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke test: few repeats, {QUICK_CONFIGS} configurations, {QUICK_FRAMES} frames, results to /tmp")
    ap.add_argument("--xla-default", action="store_true",
                    help="JAX's default XLA flags (no jaxsal.xla_flags.apply()): bench_tracker.xla_default.{md,json}")
    args = ap.parse_args()
    if not args.xla_default:  # as the jaxsal command does, before JAX starts its backend (jax.devices() below)
        xla_flags.apply()
        xla_flags.unroll_threefry()
    t_start = time.perf_counter()
    load_start = [round(x, 2) for x in os.getloadavg()]
    rep_run, rep_prof = (2, 3) if args.quick else (5, 10)
    res = {"command": "/work/main/.venv/bin/python experiments/bench_tracker.py",
           "date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
           "machine": machine(),
           "versions": {"python": platform.python_version(), "jax": jax.__version__, "jaxlib": jaxlib.__version__,
                        "numpy": np.__version__, "opencv": cv2.__version__},
           "jax_devices": [str(d) for d in jax.devices()], "load_avg_start": load_start, "git": git_state(),
           "xla_flags": os.environ.get("XLA_FLAGS", ""),
           "targets": {"fps_n256": TARGET_FPS, "ratio_vs_numpy": TARGET_RATIO, "first_compile_s": TARGET_COMPILE_S}}
    print(f"{res['date_utc']} {res['machine']['cpu']} x{os.cpu_count()} load {load_start}", flush=True)
    seq = datasets.load_sequence(OTB / SEQ)
    frames = np.asarray(datasets.load_frames(seq))
    configs, numpy_ns = CONFIGS, NUMPY_NS
    if args.quick:  # a smoke test of every part: fewer frames, configurations and particle counts
        frames, numpy_ns = frames[:QUICK_FRAMES], QUICK_NUMPY_NS
        configs = CONFIGS[:QUICK_CONFIGS] + [c for c in CONFIGS if c[0] == DEFAULT_LABEL]
    box = np.asarray(seq.groundtruth[0], np.float64)
    res["settings"] = {"sequence": SEQ, "T": int(frames.shape[0]), "frame_hw": list(frames.shape[1:3]),
                       "box_otb": box.tolist(), "rounds": rep_run,
                       "repeats_profile": rep_prof, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
                       "quick": args.quick}
    prm = TrackerParams()

    # fresh-process compile first, while this process holds no CPU
    res["fresh_compile"] = fresh_compile(256)
    print(f"fresh compile N=256: {res['fresh_compile']}", flush=True)
    res["fresh_compile_full"] = fresh_compile(256, "full")
    print(f"fresh compile full N=256: {res['fresh_compile_full']}", flush=True)

    res["validation"] = validate(frames, box, TrackerConfig(n_particles=256), prm, n_steps=2 if args.quick else 4)
    print("validation:", json.dumps(res["validation"]), flush=True)

    res["jax"] = time_jax(frames, box, configs, prm, rep_run)
    for label, rr in res["jax"].items():
        print(f"jax {label}: {rr['fps_median']:.1f} FPS ({rr['steady_ms_per_frame_median']:.2f} ms/frame, p90 "
              f"{rr['steady_ms_per_frame_p90']:.2f}); track() {rr['track_call_fps']:.1f} FPS; "
              f"compile {rr['compile_in_process_s']:.1f} s", flush=True)

    res["numpy"], res["ratios"] = {}, {}
    for n in numpy_ns:
        warm, timed = ((1, 3) if args.quick else ((2, 12) if n <= 256 else (1, 6)))
        r = res["numpy"][str(n)] = time_numpy(frames, box, TrackerConfig(n_particles=n), prm, warm, timed)
        jms = res["jax"][f"fused N={n}"]["steady_ms_per_frame_median"]
        sms = jax_step_only(frames, box, TrackerConfig(n_particles=n), prm, rep_prof)
        res["ratios"][str(n)] = {"jax_ms": jms, "jax_step_only_ms": sms,
                                 "ratio_frame": r["frame"]["median_s"] * 1e3 / jms,
                                 "ratio_step": r["step"]["median_s"] * 1e3 / sms}
        print(f"numpy N={n}: features {r['features']['median_s']*1e3:.1f} ms, step {r['step']['median_s']*1e3:.1f} ms"
              f" -> x{res['ratios'][str(n)]['ratio_frame']:.1f} vs JAX {jms:.2f} ms", flush=True)

    res["profile"] = profile(frames, box, TrackerConfig(n_particles=256), prm, rep_prof)
    print("profile:", json.dumps(res["profile"]), flush=True)

    for r in res["jax"].values():
        r.pop("boxes", None)
    t_steps = frames.shape[0] - 1
    c = TrackerConfig().chunk
    padded = -(-t_steps // c) * c
    ref_np = res["numpy"]["256"]["frame"]["median_s"] * 1e3
    res["notes"] = [
        "The three modes differ only in eq. 10's alpha: every mode computes the colour, saliency and ring "
        "histograms of all particles, so their costs are the same up to noise; differences between the mode rows "
        "are the contention of the moment.",
        f"`track` pads the last chunk to the static chunk size: {t_steps} steps run as {padded} "
        f"({padded - t_steps} padded, {100 * (padded - t_steps) / padded:.0f}% of the chunk work), and the FPS "
        "counts only the real frames.",
        f"The two speed targets together ask for a NumPy frame of at least {TARGET_RATIO:.0f} / {TARGET_FPS:.0f} "
        f"s = {TARGET_RATIO / TARGET_FPS * 1e3:.0f} ms; this faithful per-particle baseline takes {ref_np:.0f} ms "
        f"at N = 256 (features {res['numpy']['256']['features']['median_s'] * 1e3:.0f} ms of it), so 300 FPS "
        f"would give only {ref_np / (1e3 / TARGET_FPS):.0f}x.",
    ]
    git_end = git_state()
    res["src_changed_during_run"] = git_end["src_sha256_12"] != res["git"]["src_sha256_12"]
    if res["src_changed_during_run"]:
        res["git_end"] = git_end
    res["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    # this script itself keeps ~2 threads busy, so the end load includes ~1-2 of its own
    res["contended"] = load_start[0] > 1.5 or res["load_avg_end"][0] > 2.5
    res["script_seconds"] = time.perf_counter() - t_start
    out = Path("/tmp") if args.quick else OUT
    out.mkdir(parents=True, exist_ok=True)
    stem = "bench_tracker.xla_default" if args.xla_default else "bench_tracker"
    (out / f"{stem}.json").write_text(json.dumps(res, indent=1))
    write_md(res, out / f"{stem}.md")
    print(f"wrote {out}/{stem}.{{md,json}} in {res['script_seconds']:.0f} s; load end {res['load_avg_end']}")


if __name__ == "__main__":
    main()
