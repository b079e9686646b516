"""Benchmark of the feature kernels (GitHub issue 2): box histograms, HSI bin maps, fused saliency.

On this CPU, median after warm-up, compile time apart (DESIGN.md, "Measuring"):

* colour + saliency box histograms (``jaxsal.histogram.box_histograms``, both
  under one ``jax.jit``) for N in {64, 256, 1024} particles and G in
  {16, 24, 32}, given the precomputed bin maps of a real 640x360 frame:
  the full-resolution HSI bin map (256 bins) and the fused saliency map at
  working size (16 bins, boxes scaled by 1/k). Target: N = 256, G = 24 <= 1.5 ms.
* the full-frame HSI bin map per frame (vmapped over 64 frames, and one frame).
* fused saliency maps (``fused_saliency_batch``) of 64 real frames, per frame.
  Target: <= 1 ms per frame.
* the same computations in plain NumPy (per-particle Python loop, per-frame
  Python loop, like the paper's MATLAB), checked against JAX; ratio = NumPy /
  JAX in the same run. Target >= 20x.
* sampling honesty: Bhattacharyya distance between the G x G grid histogram
  of the first GT box of every sequence and its exact full-pixel
  Epanechnikov histogram.

    .venv/bin/python experiments/bench_features.py [--quick]

Writes experiments/results/bench_features.{md,json}.
"""

from __future__ import annotations

import os

import _machine  # experiments/_machine.py: the CPU and its ISA

# The NumPy baselines' small matrix products (the saliency smoothing) run on
# OpenBLAS; with its default threads on this oversubscribed 2-core machine a
# 72x72 @ 72x128 product took ~14 ms instead of ~35 us. One thread is the fair
# (fastest) setting for the baseline; XLA does not use OpenBLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import functools
import json
import platform
import sys
import time
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

from jaxsal import datasets
from jaxsal.color import hsi_bin_indices, rgb_to_hsi
from jaxsal.histogram import bhattacharyya_distance, box_histogram, box_histograms, grid_samples, saliency_bin_indices
from jaxsal.saliency import (
    FLAT_RTOL,
    MOTION_FLOOR,
    PHASE_RTOL,
    fused_saliency,
    fused_saliency_batch,
    working_factor,
    working_shape,
)

OTB = Path(__file__).resolve().parents[2] / "shared" / "data" / "otb"
OUT = Path(__file__).resolve().parent / "results"
SEQ = "DragonBaby"  # 640x360, 113 frames
NS = (64, 256, 1024)
GS = (16, 24, 32)
G_HONEST = (16, 24, 32, 48)
T = 64
LONG_SIDE = 128
N_COLOR, N_SAL = 256, 16
SEED = 0
POS_SIGMA, LOG_SCALE_SIGMA = 10.0, 0.1  # particle jitter: px and log-scale


# ------------------------------------------------------------------ timing
def bench(fn, *args, repeats=30, warmup=3):
    """First-call time, then median / p90 over ``repeats`` calls after ``warmup`` (seconds)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    for _ in range(warmup):
        jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    ts = np.asarray(ts)
    med = float(np.median(ts))
    return out, {"first_s": first, "median_s": med, "p90_s": float(np.percentile(ts, 90)),
                 "min_s": float(ts.min()), "compile_s": max(first - med, 0.0), "repeats": int(repeats)}


# ------------------------------------------------------------------ data
def read_rgb(path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def otb_to_internal(box) -> np.ndarray:
    """OTB 1-based (x, y, w, h) -> internal 0-based continuous (cx, cy, w, h)."""
    x, y, w, h = (float(v) for v in box)
    return np.array([x - 1 + w / 2, y - 1 + h / 2, w, h], np.float64)


def particles(box: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` boxes around ``box``: Gaussian jitter of the centre and of the log-scale."""
    out = np.empty((n, 4), np.float32)
    out[:, 0] = box[0] + rng.normal(0, POS_SIGMA, n)
    out[:, 1] = box[1] + rng.normal(0, POS_SIGMA, n)
    s = np.exp(rng.normal(0, LOG_SCALE_SIGMA, n))
    out[:, 2] = box[2] * s
    out[:, 3] = box[3] * s
    return out


# ------------------------------------------------------------------ NumPy baselines
def np_grid(grid: int):
    """The G x G sample grid written out plainly (offsets in box fractions, Epanechnikov weights)."""
    c = (np.arange(grid) + 0.5) / grid - 0.5
    offs, wts = [], []
    for v in c:  # rows (y) outer, columns (x) inner, as meshgrid 'xy'
        for u in c:
            r2 = (2 * u) ** 2 + (2 * v) ** 2
            if r2 < 1.0:
                offs.append((u, v))
                wts.append(1.0 - r2)
    return np.asarray(offs, np.float32), np.asarray(wts, np.float32)


def np_box_histograms(bin_map: np.ndarray, boxes: np.ndarray, n_bins: int, offs, wts) -> np.ndarray:
    """Per-particle loop; inside a box: gather the grid samples, np.bincount with weights."""
    height, width = bin_map.shape
    flat_map = bin_map.ravel()
    out = np.zeros((len(boxes), n_bins), np.float32)
    for p in range(len(boxes)):
        cx, cy, w, h = boxes[p]
        xs = np.floor(cx + w * offs[:, 0]).astype(np.int64)
        ys = np.floor(cy + h * offs[:, 1]).astype(np.int64)
        inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
        if not inside.any():
            continue
        idx = flat_map[ys[inside] * width + xs[inside]]
        hist = np.bincount(idx, weights=wts[inside], minlength=n_bins)
        out[p] = hist / hist.sum()
    return out


def boundary_ties(boxes: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """Boxes with a sample coordinate within float32 round-off of a pixel edge.

    ``floor(c + w u)`` of such a sample depends on whether the product and sum
    are rounded once (fused multiply-add, as XLA may emit) or twice (NumPy), so
    JAX and NumPy may read neighbouring pixels there; both are valid float32.
    """
    b = boxes.astype(np.float64)
    o = offs.astype(np.float64)
    xs = b[:, 0:1] + b[:, 2:3] * o[None, :, 0]
    ys = b[:, 1:2] + b[:, 3:4] * o[None, :, 1]
    tie = lambda c: np.abs(c - np.round(c)) <= 2.0 ** -20 * np.maximum(np.abs(c), 1.0)
    return (tie(xs) | tie(ys)).any(axis=1)


def np_rgb_to_hsi(frame: np.ndarray) -> np.ndarray:
    """HSI of a uint8 RGB frame (eq. 3), float32, with ``np.arctan2``."""
    return np_rgb_to_hsi_float(frame.astype(np.float32) * np.float32(1.0 / 255.0))


def np_hsi_bins(hsi: np.ndarray, bins=(8, 8, 4)) -> np.ndarray:
    n_h, n_s, n_i = bins
    hb = np.floor(hsi[..., 0] * n_h + 0.5).astype(np.int32) % n_h
    sb = np.clip(np.floor(hsi[..., 1] * n_s).astype(np.int32), 0, n_s - 1)
    ib = np.clip(np.floor(hsi[..., 2] * n_i).astype(np.int32), 0, n_i - 1)
    return (hb * n_s + sb) * n_i + ib


def np_downsample(frame: np.ndarray, k: int) -> np.ndarray:
    height, width, _ = frame.shape
    h, w = -(-height // k), -(-width // k)
    img = np.pad(frame, ((0, h * k - height), (0, w * k - width), (0, 0)), mode="edge").astype(np.uint32)
    rows = sum(img[i::k] for i in range(k))  # strided sums: ~9x faster here than reshape(h, k, w, k, 3).sum
    sums = sum(rows[:, j::k] for j in range(k))
    return sums.astype(np.float32) * np.float32(1.0 / (255.0 * k * k))


def np_gauss(n: int, sigma: float) -> np.ndarray:
    i = np.arange(n, dtype=np.float32)
    g = np.exp(-0.5 * (i[:, None] - i[None, :]) ** 2 / np.float32(sigma) ** 2)
    return g / g.sum(axis=1, keepdims=True)


def np_pft(f: np.ndarray, gy, gx) -> np.ndarray:
    if np.iscomplexobj(f):
        spec = np.fft.fft2(f)
    else:
        spec = np.fft.rfft2(f)
    mag = np.abs(spec)
    ok = mag > PHASE_RTOL * mag.max()
    phase = np.where(ok, spec / np.where(ok, mag, 1.0), 0.0)
    recon = np.fft.ifft2(phase) if np.iscomplexobj(f) else np.fft.irfft2(phase, s=f.shape)
    power = (recon.real ** 2 + recon.imag ** 2).astype(np.float32) if np.iscomplexobj(recon) else recon ** 2
    sm = gy @ power.astype(np.float32) @ gx.T
    lo, span = sm.min(), sm.max() - sm.min()
    if span > FLAT_RTOL * max(np.abs(sm).max(), 1e-30):
        return (sm - lo) / span
    return np.zeros_like(sm)


def np_fused_saliency_batch(frames: np.ndarray, long_side=LONG_SIDE, sigma=3.0) -> np.ndarray:
    """Python loop over frames; per frame downsample, HSI, three PFTs with np.fft, fuse (1/3 each)."""
    k = working_factor(frames.shape[1], frames.shape[2], long_side)
    h, w = working_shape(frames.shape[1], frames.shape[2], long_side)
    gy, gx = np_gauss(h, sigma), np_gauss(w, sigma)
    out = np.empty((len(frames), h, w), np.float32)
    prev_i = None
    for t in range(len(frames)):
        small = np_downsample(frames[t], k)
        inten = small.mean(axis=-1)
        hsi = np_rgb_to_hsi_float(small)
        chroma = (hsi[..., 1] * np.exp(2j * np.pi * hsi[..., 0])).astype(np.complex64)
        s_c = np_pft(chroma, gy, gx)
        s_i = np_pft(hsi[..., 2], gy, gx)
        m = np.abs(hsi[..., 2] - (hsi[..., 2] if prev_i is None else prev_i))
        s_m = np_pft(np.maximum(m - np.float32(MOTION_FLOOR), 0.0).astype(np.float32), gy, gx)
        out[t] = (s_c + s_i + s_m) / 3.0
        prev_i = inten
    return out


def np_rgb_to_hsi_float(rgb: np.ndarray) -> np.ndarray:
    """:func:`np_rgb_to_hsi` for a float image already in [0, 1]."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    total = r + g + b
    i = total / np.float32(3.0)
    theta = np.arctan2(np.float32(np.sqrt(3.0)) * (g - b), 2 * r - g - b)
    h = np.mod(theta / np.float32(2 * np.pi), np.float32(1.0))
    h[h >= 1.0] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(total > 0, 1.0 - 3.0 * rgb.min(axis=-1) / total, 0.0).astype(np.float32)
    return np.stack([h, np.clip(s, 0.0, 1.0), i], axis=-1)


def full_pixel_histogram(bin_map: np.ndarray, box: np.ndarray, n_bins: int):
    """Exact Epanechnikov histogram: every pixel whose centre lies in the box, weight 1 - r^2."""
    height, width = bin_map.shape
    cx, cy, w, h = (float(v) for v in box)
    x0, x1 = max(int(np.floor(cx - w / 2)), 0), min(int(np.ceil(cx + w / 2)), width)
    y0, y1 = max(int(np.floor(cy - h / 2)), 0), min(int(np.ceil(cy + h / 2)), height)
    xc = np.arange(x0, x1) + 0.5
    yc = np.arange(y0, y1) + 0.5
    dx = (xc - cx) / (w / 2)
    dy = (yc - cy) / (h / 2)
    in_x = np.abs(dx) < 1.0  # centre strictly inside the box
    in_y = np.abs(dy) < 1.0
    r2 = dy[:, None] ** 2 + dx[None, :] ** 2
    wts = np.where(in_y[:, None] & in_x[None, :], np.maximum(1.0 - r2, 0.0), 0.0)
    n_pix = int((in_y[:, None] & in_x[None, :]).sum())
    if wts.sum() <= 0:  # no pixel centre inside the (tiny) box
        return None, n_pix
    hist = np.bincount(bin_map[y0:y1, x0:x1].ravel(), weights=wts.ravel(), minlength=n_bins)
    return hist / hist.sum(), n_pix


# ------------------------------------------------------------------ main
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke test; not for the results)")
    args = ap.parse_args()
    rep_jax, rep_np = (5, 3) if args.quick else (50, 20)
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    res: dict = {"command": "/work/main/.venv/bin/python experiments/bench_features.py",
                 "date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                 "machine": {"cpu": _machine.cpu(), "cores": os.cpu_count(), "platform": platform.platform()},
                 "versions": {"python": platform.python_version(), "jax": jax.__version__,
                              "jaxlib": jaxlib.__version__, "numpy": np.__version__, "opencv": cv2.__version__},
                 "jax_devices": [str(d) for d in jax.devices()],
                 "load_avg_start": [round(x, 2) for x in load_start], "settings": {
                     "sequence": SEQ, "T": T, "long_side": LONG_SIDE, "n_color_bins": N_COLOR,
                     "n_saliency_bins": N_SAL, "particle_pos_sigma_px": POS_SIGMA,
                     "particle_log_scale_sigma": LOG_SCALE_SIGMA, "seed": SEED,
                     "repeats_jax": rep_jax, "repeats_numpy": rep_np, "warmup": 3,
                     "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")},
                 "git": _git_state()}
    print(f"{res['date_utc']}  {res['machine']['cpu']} x{os.cpu_count()}  load {load_start}", flush=True)

    # ---- data: DragonBaby frames 1..T, first GT box
    seq_dir = OTB / SEQ
    frames = np.stack([read_rgb(seq_dir / "img" / f"{i:04d}.jpg") for i in range(1, T + 1)])
    gt0 = datasets.read_groundtruth(seq_dir / "groundtruth_rect.txt")[0]
    H, W = frames.shape[1:3]
    k = working_factor(H, W, LONG_SIDE)
    res["settings"].update(frame_hw=[int(H), int(W)], working_factor=k,
                           working_hw=list(working_shape(H, W, LONG_SIDE)), gt_box_otb=gt0.tolist())
    box0 = otb_to_internal(gt0)

    # ---- bin maps of frame 2 (motion against frame 1), used for the histogram benchmark
    binmap_one = jax.jit(lambda f: hsi_bin_indices(rgb_to_hsi(f)))
    cbin = jax.block_until_ready(binmap_one(frames[1]))
    sal = fused_saliency(frames[1], frames[0], long_side=LONG_SIDE)
    sbin = jax.block_until_ready(saliency_bin_indices(sal, N_SAL))
    cbin_np, sbin_np = np.asarray(cbin), np.asarray(sbin)

    # ---- 1. histograms, N x G
    rng = np.random.default_rng(SEED)
    hist_rows = []
    for n in NS:
        boxes_np = particles(box0, n, rng)
        boxes = jnp.asarray(boxes_np)
        for g in GS:
            offs, wts = np_grid(g)
            lo, lw = grid_samples(g)
            assert np.array_equal(offs, lo) and np.allclose(wts, lw, atol=1e-7)

            @jax.jit
            def both(cb, sb, bx, g=g):
                return (box_histograms(cb, bx, n_bins=N_COLOR, grid=g),
                        box_histograms(sb, bx / k, n_bins=N_SAL, grid=g))

            color_only = jax.jit(functools.partial(box_histograms, n_bins=N_COLOR, grid=g))
            sal_only = jax.jit(lambda sb, bx, g=g: box_histograms(sb, bx / k, n_bins=N_SAL, grid=g))
            (hc, hs), tb = bench(both, cbin, sbin, boxes, repeats=rep_jax)
            _, tc = bench(color_only, cbin, boxes, repeats=rep_jax)
            _, ts = bench(sal_only, sbin, boxes, repeats=rep_jax)

            def np_both(bx=boxes_np, offs=offs, wts=wts):
                return (np_box_histograms(cbin_np, bx, N_COLOR, offs, wts),
                        np_box_histograms(sbin_np, bx / np.float32(k), N_SAL, offs, wts))

            (nc, ns), tn = bench(np_both, repeats=rep_np, warmup=1)
            ec = np.abs(np.asarray(hc) - nc).max(axis=1)
            es = np.abs(np.asarray(hs) - ns).max(axis=1)
            tc_, ts_ = boundary_ties(boxes_np, offs), boundary_ties(boxes_np / np.float32(k), offs)
            dc, ds = float(ec.max()), float(es.max())
            dc_clean = float(ec[~tc_].max(initial=0.0))
            ds_clean = float(es[~ts_].max(initial=0.0))
            n_diff = int((ec > 1e-5).sum() + (es > 1e-5).sum())
            # every histogram that differs must be one with a pixel-edge round-off tie
            assert dc_clean < 1e-5 and ds_clean < 1e-5, (n, g, dc_clean, ds_clean)
            row = {"N": n, "G": g, "K_samples": int(len(wts)), "jax_both": tb, "jax_color": tc, "jax_saliency": ts,
                   "numpy_both": tn, "ratio": tn["median_s"] / tb["median_s"],
                   "max_abs_diff_color": dc, "max_abs_diff_saliency": ds,
                   "max_abs_diff_color_no_ties": dc_clean, "max_abs_diff_saliency_no_ties": ds_clean,
                   "histograms_differing_gt_1e-5": n_diff,
                   "boxes_with_ties_color": int(tc_.sum()), "boxes_with_ties_saliency": int(ts_.sum())}
            hist_rows.append(row)
            print(f"hist N={n:5d} G={g}: jax {tb['median_s']*1e3:7.3f} ms (p90 {tb['p90_s']*1e3:.3f}, "
                  f"compile {tb['compile_s']:.2f} s; colour {tc['median_s']*1e3:.3f}, sal {ts['median_s']*1e3:.3f}) "
                  f"numpy {tn['median_s']*1e3:8.2f} ms  x{row['ratio']:.1f}  diff {dc:.1e}/{ds:.1e} "
                  f"(no ties {dc_clean:.1e}/{ds_clean:.1e}; {n_diff} hists differ)", flush=True)
    res["histograms"] = hist_rows

    # ---- 2. full-frame HSI bin map, vmapped over T frames and one frame
    frames_dev = jax.block_until_ready(jnp.asarray(frames))
    binmap_batch = jax.jit(jax.vmap(lambda f: hsi_bin_indices(rgb_to_hsi(f))))
    bm, tbm = bench(binmap_batch, frames_dev, repeats=max(rep_jax // 2, 5))
    _, tbm1 = bench(jax.jit(lambda f: hsi_bin_indices(rgb_to_hsi(f))), frames_dev[1], repeats=rep_jax)

    def np_binmaps(fr=frames):
        return np.stack([np_hsi_bins(np_rgb_to_hsi(f)) for f in fr])

    bm_np, tbm_np = bench(np_binmaps, repeats=max(rep_np // 2, 3) if args.quick else rep_np, warmup=1)
    bm_j = np.asarray(bm)
    mism = int((bm_j != bm_np).sum())
    mism_by = {c: int((a != b).sum()) for c, a, b in zip(
        "HSI", (bm_j // 32, bm_j // 4 % 8, bm_j % 4), (bm_np // 32, bm_np // 4 % 8, bm_np % 4))}
    res["binmap"] = {"T": T, "jax_batch": tbm, "jax_per_frame_ms": tbm["median_s"] / T * 1e3,
                     "jax_per_frame_p90_ms": tbm["p90_s"] / T * 1e3, "jax_single_frame": tbm1,
                     "numpy_batch": tbm_np, "numpy_per_frame_ms": tbm_np["median_s"] / T * 1e3,
                     "ratio": tbm_np["median_s"] / tbm["median_s"],
                     "mismatched_pixels": mism, "mismatched_by_channel": mism_by, "pixels": int(bm_np.size)}
    print(f"binmap: jax {res['binmap']['jax_per_frame_ms']:.3f} ms/frame (batch of {T}; single "
          f"{tbm1['median_s']*1e3:.3f} ms), numpy {res['binmap']['numpy_per_frame_ms']:.3f} ms/frame, "
          f"x{res['binmap']['ratio']:.1f}, {mism} / {bm_np.size} pixels differ", flush=True)

    # ---- 3. fused saliency of T frames
    sal_fn = lambda fr: fused_saliency_batch(fr, long_side=LONG_SIDE)[0]
    smaps, tsal = bench(sal_fn, frames_dev, repeats=max(rep_jax // 2, 5))
    _, tsal_host = bench(sal_fn, frames, repeats=max(rep_jax // 2, 5))
    smaps_np, tsal_np = bench(np_fused_saliency_batch, frames, repeats=rep_np, warmup=1)
    dsal = float(np.abs(np.asarray(smaps) - smaps_np).max())
    dsal_mean = float(np.abs(np.asarray(smaps) - smaps_np).mean())
    assert dsal < 1e-2, dsal
    res["saliency"] = {"T": T, "working_hw": list(smaps.shape[1:]), "jax_batch": tsal,
                       "jax_per_frame_ms": tsal["median_s"] / T * 1e3, "jax_per_frame_p90_ms": tsal["p90_s"] / T * 1e3,
                       "jax_batch_host_input": tsal_host, "jax_host_per_frame_ms": tsal_host["median_s"] / T * 1e3,
                       "numpy_batch": tsal_np, "numpy_per_frame_ms": tsal_np["median_s"] / T * 1e3,
                       "ratio": tsal_np["median_s"] / tsal["median_s"],
                       "max_abs_diff": dsal, "mean_abs_diff": dsal_mean}
    print(f"saliency: jax {res['saliency']['jax_per_frame_ms']:.3f} ms/frame (host input "
          f"{res['saliency']['jax_host_per_frame_ms']:.3f}), numpy {res['saliency']['numpy_per_frame_ms']:.3f} "
          f"ms/frame, x{res['saliency']['ratio']:.1f}, max diff {dsal:.1e}", flush=True)

    # ---- 4. sampling honesty: grid vs exact full-pixel histogram, first frame of every sequence
    honest = []
    seqs = datasets.list_sequences(OTB)
    for s in seqs:
        f0 = read_rgb(s.frame_paths[0])
        box = otb_to_internal(s.init_box)
        cb = np.asarray(binmap_one(f0))
        full, n_pix = full_pixel_histogram(cb, box, N_COLOR)
        kk = working_factor(f0.shape[0], f0.shape[1], LONG_SIDE)
        sb = np.asarray(saliency_bin_indices(fused_saliency(f0, long_side=LONG_SIDE), N_SAL))
        full_s, n_pix_s = full_pixel_histogram(sb, box / np.array([kk, kk, kk, kk]), N_SAL)
        row = {"sequence": s.name, "frame_hw": list(f0.shape[:2]), "box_internal": box.round(2).tolist(),
               "pixels_in_box": n_pix, "occupied_bins": int((full > 0).sum()),
               "effective_bins": float(1.0 / np.sum(full ** 2)), "working_pixels_in_box": n_pix_s,
               "color": {}, "saliency": {}}
        for g in G_HONEST:
            hg = box_histogram(cb, jnp.asarray(box, jnp.float32), n_bins=N_COLOR, grid=g)
            row["color"][g] = float(bhattacharyya_distance(hg, jnp.asarray(full, jnp.float32)))
            hgs = box_histogram(sb, jnp.asarray(box / kk, jnp.float32), n_bins=N_SAL, grid=g)
            row["saliency"][g] = (None if full_s is None else
                                  float(bhattacharyya_distance(hgs, jnp.asarray(full_s, jnp.float32))))
        k24 = len(grid_samples(24)[1])
        row["predicted_G24"] = float(np.sqrt(max(row["occupied_bins"] - 1, 0) / (8 * k24)))
        honest.append(row)
        print(f"honest {s.name:26s} {n_pix:7d} px  m={row['occupied_bins']:3d}  colour "
              + " ".join(f"G{g}={row['color'][g]:.3f}" for g in G_HONEST)
              + "  sal " + " ".join(f"G{g}={_f3(row['saliency'][g])}" for g in G_HONEST), flush=True)
    res["sampling"] = {"rows": honest,
                       "median_color": {g: float(np.median([r["color"][g] for r in honest])) for g in G_HONEST},
                       "median_saliency": {g: float(np.median([r["saliency"][g] for r in honest if r["saliency"][g] is not None]))
                                           for g in G_HONEST},
                       "K_samples": {g: int(len(grid_samples(g)[1])) for g in G_HONEST}}

    # ---- targets
    r256 = next(r for r in hist_rows if r["N"] == 256 and r["G"] == 24)
    res["targets"] = {
        "hist_N256_G24_le_1.5ms": {"value_ms": r256["jax_both"]["median_s"] * 1e3, "met": r256["jax_both"]["median_s"] <= 1.5e-3},
        "saliency_le_1ms_per_frame": {"value_ms": res["saliency"]["jax_per_frame_ms"], "met": res["saliency"]["jax_per_frame_ms"] <= 1.0},
        "numpy_ratio_ge_20": {"hist_N256_G24": r256["ratio"], "saliency": res["saliency"]["ratio"],
                              "binmap": res["binmap"]["ratio"],
                              "min_hist_ratio": min(r["ratio"] for r in hist_rows),
                              "met_hist_N256_G24": r256["ratio"] >= 20, "met_saliency": res["saliency"]["ratio"] >= 20,
                              "met_all_hist": all(r["ratio"] >= 20 for r in hist_rows)},
        "sampling_G24_lt_0.05": {"median": res["sampling"]["median_color"][24],
                                 "sequences_met": sum(r["color"][24] < 0.05 for r in honest), "sequences": len(honest)}}
    res["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["wall_s"] = time.perf_counter() - t_start
    res["quick"] = args.quick
    OUT.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    (OUT / f"bench_features{suffix}.json").write_text(json.dumps(res, indent=1, default=_json_default) + "\n")
    (OUT / f"bench_features{suffix}.md").write_text(render(res))
    print(f"done in {res['wall_s']:.0f} s, load {res['load_avg_end']}", flush=True)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(type(o))


def _git_state() -> dict:
    import subprocess

    root = Path(__file__).resolve().parents[1]
    run = lambda *a: subprocess.run(["git", *a], cwd=root, capture_output=True, text=True).stdout.strip()
    kernels = ["src/jaxsal/color.py", "src/jaxsal/histogram.py", "src/jaxsal/saliency.py"]
    import hashlib

    return {"head": run("rev-parse", "--short", "HEAD"),
            "kernels_modified_in_tree": run("status", "--porcelain", "--", *kernels).splitlines(),
            "kernel_sha256_12": {k: hashlib.sha256((root / k).read_bytes()).hexdigest()[:12] for k in kernels}}


def _f3(x):
    return "n/a" if x is None else f"{x:.3f}"


def ms(t):
    return f"{t * 1e3:.3f}"


def render(res) -> str:
    m, v, s = res["machine"], res["versions"], res["settings"]
    tg = res["targets"]
    yes = lambda b: "**met**" if b else "**not met**"
    L = ["# Feature-kernel benchmark (issue 2)", "",
         "Reproduce (from /work/main):", "", "    " + res["command"], "",
         f"Generated {res['date_utc']}: {m['cpu']}, {m['cores']} cores ({m['platform']}); Python {v['python']}, "
         f"JAX {v['jax']}, jaxlib {v['jaxlib']} ({', '.join(res['jax_devices'])}), NumPy {v['numpy']}, "
         f"OpenCV {v['opencv']}. Load average (1, 5, 15 min) at start {res['load_avg_start']}, at end "
         f"{res['load_avg_end']} (the 2 cores are shared with other work; "
         f"times are wall-clock). Whole script: {res['wall_s']:.0f} s. Kernels as in the working tree at "
         f"{res['git']['head']} (uncommitted kernel changes: {', '.join(res['git']['kernels_modified_in_tree']) or 'none'}). "
         f"NumPy runs with OPENBLAS_NUM_THREADS={s['OPENBLAS_NUM_THREADS']} (OpenBLAS threads on the loaded 2 cores made "
         "its small matrix products ~400x slower; one thread is the fast, fair setting).", "",
         f"Data: {s['sequence']} (OTB), {s['frame_hw'][1]}x{s['frame_hw'][0]} frames read with cv2 (BGR->RGB); "
         f"working factor k = {s['working_factor']} -> {s['working_hw'][1]}x{s['working_hw'][0]} saliency maps. "
         f"Particles: N boxes around the first GT box {s['gt_box_otb']} (OTB x,y,w,h), centre jitter "
         f"N(0, {s['particle_pos_sigma_px']:g} px), size x exp(N(0, {s['particle_log_scale_sigma']:g})), seed {s['seed']}.",
         "",
         f"Timing: median and p90 (min as a less load-sensitive extra) over {s['repeats_jax']} (JAX) / {s['repeats_numpy']} (NumPy) calls after "
         f"{s['warmup']} warm-up calls, `block_until_ready` on every output; compile = first call - median.", "",
         "## Targets", "",
         "| Target | Measured | |", "|---|---|---|",
         f"| colour + saliency histograms, N = 256, G = 24 <= 1.5 ms/frame | {tg['hist_N256_G24_le_1.5ms']['value_ms']:.3f} ms | {yes(tg['hist_N256_G24_le_1.5ms']['met'])} |",
         f"| fused saliency, T = 64 at 128 px, <= 1 ms/frame | {tg['saliency_le_1ms_per_frame']['value_ms']:.3f} ms | {yes(tg['saliency_le_1ms_per_frame']['met'])} |",
         f"| NumPy / JAX >= 20x, histograms N = 256, G = 24 | {tg['numpy_ratio_ge_20']['hist_N256_G24']:.1f}x | {yes(tg['numpy_ratio_ge_20']['met_hist_N256_G24'])} |",
         f"| NumPy / JAX >= 20x, histograms, all N x G | min {tg['numpy_ratio_ge_20']['min_hist_ratio']:.1f}x | {yes(tg['numpy_ratio_ge_20']['met_all_hist'])} |",
         f"| NumPy / JAX >= 20x, fused saliency | {tg['numpy_ratio_ge_20']['saliency']:.1f}x | {yes(tg['numpy_ratio_ge_20']['met_saliency'])} |",
         f"| grid vs full-pixel colour histogram, G = 24, distance < 0.05 | median {tg['sampling_G24_lt_0.05']['median']:.3f}; "
         f"{tg['sampling_G24_lt_0.05']['sequences_met']} / {tg['sampling_G24_lt_0.05']['sequences']} sequences below | "
         f"{yes(tg['sampling_G24_lt_0.05']['median'] < 0.05)} (median) |",
         "", "## Box histograms (given the bin maps), per frame", "",
         "Colour: 256-bin HSI map at 640x360; saliency H_s: 16-bin map of the fused saliency at working size, "
         "boxes / k. *Both* = the two `box_histograms` calls under one `jax.jit` (the issue's figure). "
         "NumPy: per-particle Python loop, gather + `np.bincount(weights=)` inside a box, both histograms. "
         "K = grid samples per box (r < 1). Max abs diff = largest absolute difference of a histogram entry, JAX vs NumPy "
         "(colour / H_s); *differ* = histograms (of 2N) with a difference > 1e-5. Each of those is a box with a sample "
         "whose coordinate c + w u lies within float32 round-off of a pixel edge, where XLA (fused multiply-add) "
         "and NumPy (two roundings) legitimately read neighbouring pixels; on all other boxes the max difference is "
         "< 1e-5 (asserted).",
         "",
         "| N | G | K | JAX both median ms | p90 ms | min ms | compile s | colour only ms | saliency only ms | NumPy both ms | NumPy/JAX | max abs diff | differ |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["histograms"]:
        L.append(f"| {r['N']} | {r['G']} | {r['K_samples']} | {ms(r['jax_both']['median_s'])} | {ms(r['jax_both']['p90_s'])} | {ms(r['jax_both']['min_s'])} | "
                 f"{r['jax_both']['compile_s']:.2f} | {ms(r['jax_color']['median_s'])} | {ms(r['jax_saliency']['median_s'])} | "
                 f"{r['numpy_both']['median_s']*1e3:.2f} | {r['ratio']:.1f} | {r['max_abs_diff_color']:.1e} / {r['max_abs_diff_saliency']:.1e} | {r['histograms_differing_gt_1e-5']} |")
    b, sa = res["binmap"], res["saliency"]
    L += ["", "## Per-frame maps", "",
          "| Computation | JAX median ms/frame | p90 ms/frame | min ms/frame | compile s | NumPy ms/frame | NumPy/JAX | check |",
          "|---|---|---|---|---|---|---|---|",
          f"| HSI bin map, full 640x360, `vmap` over {b['T']} frames | {b['jax_per_frame_ms']:.3f} | {b['jax_per_frame_p90_ms']:.3f} | {b['jax_batch']['min_s'] / b['T'] * 1e3:.3f} | "
          f"{b['jax_batch']['compile_s']:.2f} | {b['numpy_per_frame_ms']:.3f} | {b['ratio']:.1f} | "
          f"{b['mismatched_pixels']} / {b['pixels']} pixels in another bin (H {b['mismatched_by_channel']['H']}, "
          f"S {b['mismatched_by_channel']['S']}, I {b['mismatched_by_channel']['I']}) |",
          f"| HSI bin map, one frame per call | {ms(b['jax_single_frame']['median_s'])} | {ms(b['jax_single_frame']['p90_s'])} | {ms(b['jax_single_frame']['min_s'])} | "
          f"{b['jax_single_frame']['compile_s']:.2f} | | | |",
          f"| fused saliency (`fused_saliency_batch`), {sa['T']} frames -> {sa['working_hw'][1]}x{sa['working_hw'][0]}, frames already a JAX array | "
          f"{sa['jax_per_frame_ms']:.3f} | {sa['jax_per_frame_p90_ms']:.3f} | {sa['jax_batch']['min_s'] / sa['T'] * 1e3:.3f} | {sa['jax_batch']['compile_s']:.2f} | "
          f"{sa['numpy_per_frame_ms']:.3f} | {sa['ratio']:.1f} | max abs diff {sa['max_abs_diff']:.1e}, mean {sa['mean_abs_diff']:.1e} |",
          f"| same, frames passed as a NumPy array (host copy included) | {sa['jax_host_per_frame_ms']:.3f} | "
          f"{sa['jax_batch_host_input']['p90_s'] / sa['T'] * 1e3:.3f} | {sa['jax_batch_host_input']['min_s'] / sa['T'] * 1e3:.3f} | | | | |",
          "",
          "NumPy saliency: Python loop over frames; per frame an area downsample, HSI with `np.arctan2`, "
          "`np.fft.fft2`/`ifft2` of the chroma map and `np.fft.rfft2`/`irfft2` of intensity and motion, the same "
          "phase threshold, border-renormalised Gaussian (as matrices), min-max normalisation and eq. 9 fusion. "
          "Differences come from the library's polynomial `arctan2` and from FFT round-off.", "",
          "Bin-map check: NumPy computes the same HSI formulas with `np.arctan2` in float32. The pixels in another bin "
          "are, on inspection, exact ties on a saturation bin edge (e.g. RGB (3, 2, 7): S = 1 - 3*2/12 = 0.5 exactly, "
          "NumPy gives 0.5 -> bin 4, XLA's float32 gives 0.49999994 -> bin 3).",
          "", "## Sampling honesty: G x G grid vs exact full-pixel Epanechnikov histogram", "",
          "First frame of every sequence in /work/shared/data/otb, first GT box. Full-pixel histogram: every pixel whose "
          "centre lies strictly inside the box, weight 1 - r^2 (r = 1 on the inscribed ellipse), same bin map. "
          "Bhattacharyya distance sqrt(1 - BC) (`jaxsal.histogram.bhattacharyya_distance`). m = bins occupied by the "
          "full-pixel colour histogram, m_eff = 1 / sum(q^2); *pred. G24* = sqrt((m - 1) / (8 K)) with K = "
          f"{res['sampling']['K_samples'][24]} (i.i.d.-sampling rule of thumb, for context). H_s columns: the same on the "
          "16-bin saliency map at working size (no motion on frame 1), box / k.", "",
          "| Sequence | frame | box px (working px) | m | m_eff | " + " | ".join(f"colour G={g}" for g in G_HONEST)
          + " | pred. G24 | " + " | ".join(f"H_s G={g}" for g in G_HONEST) + " |",
          "|---|---|---|---|---|" + "---|" * (2 * len(G_HONEST) + 1)]
    for r in res["sampling"]["rows"]:
        L.append(f"| {r['sequence']} | {r['frame_hw'][1]}x{r['frame_hw'][0]} | {r['pixels_in_box']} ({r['working_pixels_in_box']}) | "
                 f"{r['occupied_bins']} | {r['effective_bins']:.1f} | " + " | ".join(f"{r['color'][g]:.3f}" for g in G_HONEST)
                 + f" | {r['predicted_G24']:.3f} | " + " | ".join(_f3(r['saliency'][g]) for g in G_HONEST) + " |")
    mc, msal = res["sampling"]["median_color"], res["sampling"]["median_saliency"]
    L.append("| **median** | | | | | " + " | ".join(f"**{mc[g]:.3f}**" for g in G_HONEST) + " | | "
             + " | ".join(f"**{msal[g]:.3f}**" for g in G_HONEST) + " |")
    L.append("")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
