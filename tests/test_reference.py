"""The kernel against the plain-NumPy reference (``tests/reference.py``): features, box cues,
the correlation template, ``kernel.init`` and ``kernel.step``; plain vs ``jit`` vs ``vmap``.

Tolerances are in units of the compared dtype's machine epsilon (:func:`tol`), each with its
reason in :data:`ULPS`. Where float32 round-off may flip a discrete decision (a histogram
sample on a pixel edge, a hue on a bin edge, a resampling index at a CDF boundary, a
threshold), the comparison asks the reference whether the case was within round-off of the
edge, allows the flip only then and requires flips to be rare; ``test_a_wrong_parameter_fails``
checks that the comparison still catches wrong maths.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as R

from jaxsal import appearance, correlation, kernel, presets
from jaxsal.config import TrackerConfig
from jaxsal.gradient import orientation_bins
from jaxsal.params import TrackerParams, stack_params
from jaxsal.saliency import downsample
from jaxsal.synthetic import synthetic_clip, textured_image

# (rtol, atol) in units of eps of the dtype compared, and why.
ULPS = {
    "same_ops": (0, 1),  # the same float32 operations in the same order
    "pixel": (0, 4),  # a mean of k^2 or 3 float32 values in another order
    "saliency": (0, 64),  # float32 FFTs (error ~ log2(hw) eps x the spectrum), smoothing, min-max scaling (seen: 10)
    "hist": (0, 16),  # bins: weights summed in float32 (JAX) vs float64 (reference), then normalised
    "state": (8, 8),  # particle states: float32 dynamics, exp / log differ by an ulp, FMA contraction
    "log_weight": (0, 128),  # eq. 10 in float32: lam rho^2 and lam_cf r (up to ~30) carry ~1 ulp of that (seen: 30)
    "box": (16, 16),  # the weighted mean of N float32 states, relative (seen: 5)
    "likelihood": (256, 8),  # confidence, rhos, contrast: exp / sqrt of float32 sums, relative
    "ess": (128, 0),  # exp(2 lse - lse) of float32 log-weights
    "fft": (0, 32),  # template / response, atol relative to the largest |entry|: float32 FFT round-off (seen: 1)
    "kernel_vs_kernel": (64, 64),  # plain / jit / vmap: the same ops, fused differently
}
# A flip (a sample read from the neighbouring pixel) changes a box histogram by one sample's weight:
# with one, downstream values may differ by these absolute amounts instead.
LOOSE = {"box": 0.05, "likelihood": 0.05, "hist": 5e-3, "fft": 1e-2}
MAX_FLIPS = 2  # per step: at most this many particles may read a pixel differently (rounding on an edge)
CDF_TOL = 1e-5  # a resampling point this close to a CDF step may pick either neighbour (float32 cumsum)
DECISION_TOL = 1e-4  # a threshold decision (update, lost, resample) this close to its threshold may flip
HUE_EDGE = 1e-6  # turns: np.arctan2 vs the polynomial (5e-7 rad) and the rounding of theta / 2 pi


def orientation_edge_tol(mag):
    """rad: the polynomial's 5e-7 and a gradient component 4 ulps off (a gray level a few ulps off) turning the
    angle by ~ 4 eps / |g|."""
    return 1e-6 + 4 * float(np.finfo(np.float32).eps) / np.maximum(mag, 1e-30)


def tol(kind: str, dtype=np.float32) -> dict:
    eps = float(np.finfo(np.dtype(dtype)).eps)
    r, a = ULPS[kind]
    return dict(rtol=r * eps, atol=a * eps)


def close(actual, desired, kind, *, scale=1.0, loose=False, err_msg=""):
    """``assert_allclose`` with the tolerance of ``kind`` (atol times ``scale``), or the LOOSE one."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    if loose and kind in LOOSE:
        t = dict(rtol=0.0, atol=LOOSE[kind] * scale)
    else:
        t = tol(kind, actual.dtype if actual.dtype.kind in "fc" else np.float32)
        t["atol"] *= scale
    np.testing.assert_allclose(actual, desired, err_msg=err_msg, **t)


def tonp(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


HW = (96, 128)
T = 3  # steps compared per configuration
SMALL = dict(n_particles=32, grid=16, saliency_grid=10, gradient_grid=8)


def _scenario(name, **overrides):
    """Preset ``name``'s configuration with the library's default parameters (the presets' tuned values
    change with each selection; the scenarios below were built to reach every branch at these)."""
    config, _ = presets.preset(name, **{k: v for k, v in overrides.items() if k not in TrackerParams._fields})
    return config, TrackerParams(**{k: v for k, v in overrides.items() if k in TrackerParams._fields})


_PAPER = {k: v for k, v in presets.PRESETS["paper"].params.items() if k in ("lam_ring", "learn_min_conf", "redetect_below", "redetect_margin")}

CONFIGS = {
    # preset "fused" (32 particles)
    "fused": _scenario("fused", n_particles=32),
    # the same compiled kernel, other parameters: saliency_mix, two lambdas, resampling every step
    "fused_mix": _scenario("fused", n_particles=32, saliency_mix=0.6, lam_saliency=25.0, resample_ess=1.0, update_max_rho=0.6),
    # colour + saliency + ring + contrast + correlation template (no ASVM, no re-detection)
    "full": _scenario("full", **SMALL, svm_budget=0, redetect_candidates=0, cf_size=16),
    # spatial colour layout and the shape cue, colour only; the colour maps at factor 2 and the saliency
    # map at factor 3; the contrast without a ring (a small lam: the 2 x 2 cells of a 9 x 7 px target are noisy)
    "cells": (TrackerConfig(**SMALL, color_cells=2, gradient_bins=6, likelihood="color", color_long_side=64,
                            long_side=48, ring=0.0, surround=2.0), TrackerParams(lam=4.0, update_max_rho=0.7)),
    # eq. 10 as printed (one lambda, no ring) with re-detection on every frame ("paper" without the ASVM)
    "paper": _scenario("paper", **SMALL, svm_budget=0, **_PAPER),
}


@functools.cache
def clip():
    c = synthetic_clip(seed=2, n_frames=240, height=HW[0], width=HW[1], occlusion=None)
    return c.frames[:T + 1], c.boxes[:T + 1]


@functools.cache
def compiled(cfg: TrackerConfig):
    k = kernel.build(cfg, HW)
    return k, jax.jit(k.features), jax.jit(k.init), jax.jit(k.step), jax.jit(k.intensity)


def frame(feats, t):
    return jax.tree_util.tree_map(lambda a: a[t], feats)


def ref_frame(cfg, feats, t):
    """Frame ``t``'s features for the reference: the kernel's maps cut from their canvases (the kernel
    itself steps on the canvases, so every comparison also checks that it reads only their corners)."""
    return tonp(kernel.crop(cfg, HW, frame(feats, t)))


@functools.cache
def run(name):
    """JAX init + T steps (each from the JAX state) and the reference on the same inputs."""
    cfg, prm = CONFIGS[name]
    cfg = cfg.replace(record_particles=True)
    _, features, init, step, intensity = compiled(cfg)
    frames, boxes = clip()
    prm_a = prm.as_arrays()
    # frame 0's motion against frame 1, as tracker.init does with next_frame
    feats = features(prm_a, frames, intensity(frames[1]))
    key = jax.random.key(7)
    state = init(key, prm_a, frame(feats, 0), jnp.asarray(boxes[0], jnp.float32))
    ref = R.Reference(cfg, prm, HW)
    out = {"cfg": cfg, "prm": prm, "feats": feats, "key": key, "states": [state], "infos": [], "refs": [], "ref": ref,
           "ref_init": ref.init(ref_frame(cfg, feats, 0), boxes[0], R.init_draws(key, cfg.n_particles)), "draws": []}
    for t in range(1, T + 1):
        kt = jax.random.fold_in(key, t)
        draws = R.step_draws(kt, cfg.n_particles)
        new, info = step(kt, prm_a, state, frame(feats, t))
        out["refs"].append(ref.step(tonp(state), ref_frame(cfg, feats, t), draws))
        out["draws"].append(draws)
        out["infos"].append(tonp(info))
        out["states"].append(new)
        state = new
    return out


# =========================================================================== 1. features


def palette_frame():
    """Every 17th uint8 level of each channel (grey axis, pure colours, S = 1/2 edges), 64 x 64."""
    v = np.arange(0, 256, 17, dtype=np.uint8)
    rgb = np.stack(np.meshgrid(v, v, v, indexing="ij"), -1).reshape(64, 64, 3)
    return rgb


def test_hsi_bins_match_except_on_hue_edges():
    """The bin map is exact but where the hue is within round-off of a hue-bin edge
    (``np.arctan2`` vs jaxsal's polynomial): there only the hue part may differ, and rarely."""
    cfg = TrackerConfig(n_particles=8)
    frames = np.stack([palette_frame(), textured_image(5, 64, 64)])
    got = np.asarray(jax.jit(kernel.build(cfg, (64, 64)).features)(TrackerParams().as_arrays(), frames).bins)
    n_h, n_s, n_i = cfg.color_bins
    for t in range(2):
        hsi = R.rgb_to_hsi(frames[t])
        want = R.hsi_bins(hsi, cfg.color_bins)
        bad = got[t] != want
        assert np.all(R.hue_edge_distance(hsi, n_h)[bad] < HUE_EDGE), "a bin differs away from a hue edge"
        assert np.all((got[t] % (n_s * n_i))[bad] == (want % (n_s * n_i))[bad]), "saturation / intensity bin differs"
        assert bad.sum() <= 0.002 * bad.size


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_downsample(k, dtype):
    img = textured_image(1, 25, 38)
    img = img if dtype == np.uint8 else (img / 255.0).astype(np.float32)
    got = np.asarray(jax.jit(downsample, static_argnums=1)(img, k))
    close(got, R.downsample(img, k), "same_ops" if dtype == np.uint8 else "pixel")


@pytest.mark.parametrize("name", ["full", "cells"])
def test_frame_features(name):
    """PFT saliency components, the working intensity, gradient bins and magnitudes and the gray map
    against the reference's own features of the same frames."""
    r = run(name)
    cfg, prm = r["cfg"], r["prm"]
    frames, _ = clip()
    got = tonp(kernel.crop(cfg, HW, r["feats"]))
    prev = R.frame_intensity(frames[1], cfg.long_side)
    for t in range(len(frames)):
        want = R.frame_features(cfg, prm, frames[t], prev)
        prev = want.intensity
        close(got.intensity[t], want.intensity, "pixel", err_msg="intensity")
        for c, what in enumerate(("colour", "intensity", "motion")):
            close(got.saliency[t, c], want.saliency[c], "saliency", err_msg=f"S_{what}, frame {t}")
        assert float(want.saliency[2].max()) == 1.0  # motion present: the comparison is not of zeros
        bins, gray, ori, mag, theta = R.color_maps(cfg, frames[t])
        if cfg.cf_size:
            close(got.gray[t], gray, "pixel", err_msg="gray")
        if cfg.gradient_bins:
            close(got.magnitude[t], mag, "pixel", scale=2, err_msg="gradient magnitude")
            bad = got.orientation[t] != ori
            # The kernel's gray map differs from the reference's by an ulp in places (its mean over the channels
            # rounds differently), which turns weak gradients' angles by ~eps / |g|: flips at edges only.
            assert np.all((R.orientation_edge_distance(theta, cfg.gradient_bins) < orientation_edge_tol(mag))[bad])
            assert bad.sum() <= 0.01 * bad.size
        bad = got.bins[t] != bins
        assert bad.sum() <= 0.002 * bad.size


def test_orientation_bins_direct():
    gray = textured_image(9, 40, 50).mean(axis=-1).astype(np.float32) / 255.0
    for n in (4, 6, 9):
        bins, mag = (np.asarray(a) for a in jax.jit(orientation_bins, static_argnums=1)(gray, n))
        rb, rm, theta = R.orientation_bins(gray, n)
        close(mag, rm, "pixel")
        bad = bins != rb
        assert np.all((R.orientation_edge_distance(theta, n) < orientation_edge_tol(rm))[bad])
        assert bad.sum() <= 0.002 * bad.size


# =========================================================================== 2. box cues


def random_boxes(rng, n, height, width):
    """Boxes anywhere, of any size, partly or wholly outside the frame, and a few zero-area ones."""
    cx = rng.uniform(-0.3 * width, 1.3 * width, n)
    cy = rng.uniform(-0.3 * height, 1.3 * height, n)
    w = np.exp(rng.uniform(np.log(0.5), np.log(1.2 * width), n))
    h = np.exp(rng.uniform(np.log(0.5), np.log(1.2 * height), n))
    b = np.stack([cx, cy, w, h], axis=1).astype(np.float32)
    b[:4, 2:] = 0.0  # zero-area: the single pixel under the centre
    b[4] = [width / 2, height / 2, 16.0, 12.0]  # integer-valued
    b[5] = [-40.0, 10.0, 8.0, 8.0]  # wholly outside: all-zero histograms
    return b


@pytest.mark.parametrize("name", ["full", "cells"])
def test_box_features_of_random_boxes(name):
    """Colour (with cells), saliency, ring and gradient histograms of 200 boxes and the surroundings."""
    r = run(name)
    cfg, prm, ref = r["cfg"], r["prm"], r["ref"]
    maps = appearance.frame_maps(cfg, prm.as_arrays(), frame(r["feats"], 1), HW)
    boxes = random_boxes(np.random.default_rng(0), 200, *HW)
    got = tonp(jax.jit(appearance.box_features, static_argnums=0)(cfg, maps, jnp.asarray(boxes)))
    (hc, wc), (hs, ws) = kernel.map_shapes(cfg, HW)
    sizes = [(hc, wc), (hs, ws), (hs, ws), (hc, wc), (hc, wc), (hc, wc)]  # the maps' true sizes on their canvases
    rmaps = R.Maps(*(None if a is None else np.asarray(a)[:m, :n] for a, (m, n) in zip(maps[:6], sizes, strict=True)))
    want = ref.box_features(rmaps, boxes)
    assert not want.color[5].any() and not got.color[5].any()
    fields = ["color", "saliency", "cells", "ring", "gradient"]
    n_flips = 0
    for i in range(len(boxes)):
        for f in fields:
            g, w = getattr(got, f), getattr(want, f)
            if w is None:
                assert g is None
                continue
            try:
                close(g[i], w[i], "hist", err_msg=f"{f} of box {i} {boxes[i]}")
            except AssertionError:
                if not want.ambiguous[i]:  # a sample on a pixel edge may read its neighbour; nothing else differs
                    raise
                n_flips += 1
    assert n_flips <= 2
    # the kernel's fused saliency map and its bins, from the same components
    close(np.asarray(maps.saliency)[:hs, :ws], ref.maps(ref_frame(cfg, r["feats"], 1)).saliency, "pixel")


# =========================================================================== 3. correlation template


def test_correlation_template_learn_response_and_read():
    frames, _ = clip()
    g0, g1 = (f.astype(np.float32).mean(-1) / 255.0 for f in frames[:2])
    box = np.array([60.3, 41.7, 21.0, 17.5], np.float32)
    kw = dict(padding=2.5, n_orientations=6)
    patch = np.asarray(jax.jit(correlation.patch_channels, static_argnames=("size", "padding", "n_orientations"))(
        g0, jnp.asarray(box), size=32, **kw))
    close(patch, R.patch_channels(g0, box, 32, 2.5, 6), "fft", scale=float(np.abs(patch).max()))
    t0 = correlation.empty(32, 6)
    jl = jax.jit(correlation.learn, static_argnames=("padding", "n_orientations"))
    a = jl(t0, g0, jnp.asarray(box), rate=0.3, sigma=1.2, **kw)  # first frame: rate 1
    b = jl(a, g1, jnp.asarray(box + 1.3), rate=0.3, sigma=1.2, **kw)
    ra = R.cf_learn(R.empty_template(32, 6), g0, box, rate=0.3, padding=2.5, sigma=1.2, n_orient=6)
    rb = R.cf_learn(ra, g1, box + 1.3, rate=0.3, padding=2.5, sigma=1.2, n_orient=6)
    for got, want in ((a, ra), (b, rb)):
        assert bool(got.learned) and bool(want.learned)
        close(got.num, want.num, "fft", scale=float(np.abs(want.num).max()))
        close(got.den, want.den, "fft", scale=float(np.abs(want.den).max()))
    same = jl(b, g1, jnp.asarray(box), rate=0.3, sigma=1.2, learn=False, **kw)
    np.testing.assert_array_equal(same.den, b.den)
    window = box + np.array([2.0, -1.5, 0.0, 0.0], np.float32)
    resp = np.asarray(jax.jit(correlation.response, static_argnames=("padding", "n_orientations"))(
        b, g1, jnp.asarray(window), reg=0.02, **kw))
    want = R.cf_response(rb, g1, window, padding=2.5, reg=0.02, n_orient=6)
    close(resp, want, "fft", scale=float(np.abs(want).max()))
    # read at random centres around (and beyond) the window, bilinear and circular
    rng = np.random.default_rng(1)
    centres = (window[:2] + rng.uniform(-1, 1, (64, 2)) * window[2:] * 1.4).astype(np.float32)
    got = np.asarray(jax.jit(correlation.read_response, static_argnums=3)(jnp.asarray(want), jnp.asarray(window),
                                                                          jnp.asarray(centres), 2.5))
    close(got, [R.cf_read(want, window, c, 2.5) for c in centres], "fft", scale=float(np.abs(want).max()))


@pytest.mark.xfail(strict=True, reason="correlation.read_response: jnp.mod(d, S) of a displacement a few ulps below 0 "
                                      "rounds to S; the gather then clamps to column S - 1 (displacement -1)")
def test_read_response_just_left_of_the_window_centre():
    r = np.zeros((32, 32), np.float32)
    r[0, 0], r[0, 31] = 1.0, 0.25
    window = np.array([40.0, 30.0, 60.0, 50.0], np.float32)
    centre = np.array([[np.nextafter(np.float32(40.0), np.float32(0.0)), 30.0]], np.float32)  # 1 ulp to the left
    got = float(correlation.read_response(jnp.asarray(r), jnp.asarray(window), jnp.asarray(centre), 2.5)[0])
    assert got == pytest.approx(R.cf_read(r, window, centre[0], 2.5), abs=1e-5)  # ~1.0 (displacement ~ 0)


# =========================================================================== 4. init and step


def compare_models(got, want, *, loose=False, what=""):
    for f in ("color", "saliency", "cells", "background", "gradient"):
        g, w = getattr(got, f), getattr(want, f)
        assert (g is None) == (w is None), f
        if w is not None:
            close(g, w, "hist", loose=loose, err_msg=f"{what} model {f}")
    if want.template is not None:
        assert bool(got.template.learned) == bool(want.template.learned)
        for f in ("num", "den"):
            w = np.asarray(getattr(want.template, f))
            close(getattr(got.template, f), w, "fft", scale=float(np.abs(w).max()), loose=loose,
                  err_msg=f"{what} template {f}")


def _matches(a, b):
    return np.allclose(a, b, **tol("state"))


def compare_step(state, new, info, r: R.StepResult, cfg) -> dict:
    """Assert that JAX's ``(new, info)`` from ``state`` is the reference's ``r``; return what flipped."""
    n = cfg.n_particles
    flips = {}
    # Threshold decisions: equal, or the reference is within round-off of the threshold.
    for name in ("updated", "lost", "redetected"):
        if bool(getattr(info, name)) != bool(r.info[name]):
            assert abs(r.extra["margins"][name]) < DECISION_TOL, f"{name} differs"
            flips[name] = True
    # The particles before resampling and their weights.
    close(info.particles, r.info["particles"], "state", err_msg="particles before resampling")
    lw_j, lw_r = np.log(info.particle_weights), r.extra["log_w"]
    d = lw_j - lw_r
    bad = np.abs(d) > tol("log_weight")["atol"]
    if bad.any():  # a flipped sample moves one particle's log-likelihood (and the normalisation of all)
        d = d - np.median(d)
        bad = np.abs(d) > tol("log_weight")["atol"]
        assert not np.any(bad & ~r.extra["ambiguous"]), f"log-weights differ at {np.flatnonzero(bad & ~r.extra['ambiguous'])}"
        assert bad.sum() <= MAX_FLIPS
        flips["samples"] = int(bad.sum())
    loose = bool(flips.get("samples")) or r.extra["est_ambiguous"]
    close(info.box, r.info["box"], "box", loose=bool(flips.get("samples")), err_msg="estimate")
    for f in ("confidence", "rho_color", "rho_saliency", "rho_gradient", "contrast", "cf_response"):
        close(getattr(info, f), r.info[f], "likelihood", loose=loose, err_msg=f)
    close(info.alpha, r.info["alpha"], "likelihood", loose=bool(flips.get("samples")), err_msg="alpha")
    close(info.ess, r.info["ess"], "ess", loose=bool(flips.get("samples")), err_msg="ess")
    assert not bool(info.learned) and float(info.svm_score) == 0.0  # no ASVM
    # The state after the step.
    if not flips.get("updated") and not flips.get("lost"):
        compare_models(new.models, r.state.models, loose=loose, what="updated")
    close(new.box, r.state.box, "box", loose=bool(flips.get("samples")), err_msg="state.box")
    hs, ws = np.shape(r.state.prev_intensity)  # the kernel carries it on its canvas
    np.testing.assert_array_equal(np.asarray(new.prev_intensity)[:hs, :ws], r.state.prev_intensity)
    assert not np.asarray(new.prev_intensity)[hs:].any() and not np.asarray(new.prev_intensity)[:, ws:].any()
    assert int(new.t) == int(r.state.t)
    resampled = bool(np.float32(info.ess) < np.float32(r.extra["resample_below"]))  # the kernel's own decision
    if resampled != r.extra["resampled"]:
        assert abs(r.extra["margins"]["resampled"]) < DECISION_TOL, "resampling decision differs"
        flips["resampled"] = True
        return flips
    if not resampled:
        close(new.particles, r.extra["x"], "state", err_msg="particles")
        close(new.prev_particles, r.extra["x_prev"], "state", err_msg="prev_particles")
        close(new.log_weights, r.state.log_weights, "log_weight", err_msg="log_weights")
        return flips
    # Resampled: row i is the reference's ancestor idx[i], or a neighbour when u_i sits on the CDF step between them.
    x, xp, idx, cdf, u = (r.extra[k] for k in ("x", "x_prev", "ancestors", "cdf", "u"))
    moved = 0
    for i in range(n):
        a = idx[i]
        if not _matches(new.particles[i], x[a]):
            nb = [b for b in (a - 1, a + 1) if 0 <= b < n and _matches(new.particles[i], x[b])]
            assert nb and abs(u[i] - cdf[min(a, nb[0])]) < CDF_TOL, f"resampled particle {i} is no permitted ancestor"
            a, moved = nb[0], moved + 1
        close(new.prev_particles[i], xp[a], "state", err_msg=f"prev of resampled particle {i}")
    assert moved <= MAX_FLIPS
    if moved:
        flips["ancestors"] = moved
    return flips


@pytest.mark.parametrize("name", list(CONFIGS))
def test_init_matches_reference(name):
    r = run(name)
    got, want = tonp(r["states"][0]), r["ref_init"]
    close(got.particles, want.particles, "state")
    close(got.prev_particles, want.prev_particles, "state")
    close(got.box, want.box, "box")
    np.testing.assert_array_equal(got.log_weights, want.log_weights)
    compare_models(got.models, want.models, what="initial")


@pytest.mark.parametrize("name", list(CONFIGS))
def test_steps_match_reference(name):
    r = run(name)
    flips = [compare_step(tonp(r["states"][t]), tonp(r["states"][t + 1]), r["infos"][t], r["refs"][t], r["cfg"])
             for t in range(T)]
    assert sum(len(f) for f in flips) <= 1, flips  # flips are the exception


def test_the_scenarios_exercise_every_branch():
    """The compared steps update models, learn the template, resample and re-detect (else the
    comparison above would say little about those branches)."""
    infos = {name: run(name)["infos"] for name in CONFIGS}
    refs = {name: run(name)["refs"] for name in CONFIGS}
    for n in ("fused", "full", "cells", "paper"):
        assert any(bool(i.updated) for i in infos[n]), n  # models (and in "full" the template) learned
    assert any(bool(i.lost) for i in infos["cells"]) and not all(bool(i.lost) for i in infos["cells"])
    assert all(r.extra["resampled"] for r in refs["fused_mix"])
    assert any(bool(i.redetected) or r.extra["injected"].any() for i, r in zip(infos["paper"], refs["paper"]))
    assert all(float(i.cf_response) != 0.0 for i in infos["full"])
    assert not any(bool(i.lost) for n in ("fused", "fused_mix", "paper") for i in infos[n])


PERTURB = ["lam", "lam_saliency", "lam_ring", "lam_contrast", "lam_cf", "cf_reg", "cf_rate", "cf_sigma", "velocity",
           "sigma_pos", "sigma_scale", "update_rate", "background_rate", "w_motion"]


@pytest.mark.parametrize("param", PERTURB)
def test_a_wrong_parameter_fails(param):
    """The comparison has power: a reference with one parameter 2 % off disagrees with the kernel."""
    r = run("full")
    prm = r["prm"]._replace(**{param: float(getattr(r["prm"], param)) * 1.02 + 1e-3})
    ref = R.Reference(r["cfg"], prm, HW)
    failed = 0
    for t in range(T):
        wrong = ref.step(tonp(r["states"][t]), ref_frame(r["cfg"], r["feats"], t + 1), r["draws"][t])
        try:
            compare_step(tonp(r["states"][t]), tonp(r["states"][t + 1]), r["infos"][t], wrong, r["cfg"])
        except AssertionError:
            failed += 1
    assert failed > 0


# =========================================================================== 5. plain vs jit vs vmap


def test_plain_jit_and_vmap_agree():
    """``kernel.step`` un-jitted, jitted, and vmapped over 2 parameter settings gives the same
    state and info (and the second setting matches the reference too)."""
    r = run("fused")
    cfg, prm = r["cfg"], r["prm"]
    k, _, _, step, _ = compiled(cfg)
    settings = [prm, prm._replace(lam=12.0, lam_ring=3.0, sigma_pos=0.3, saliency_mix=0.7)]
    batch = stack_params(settings)
    state, f1, key = r["states"][0], frame(r["feats"], 1), jax.random.fold_in(r["key"], 1)
    vm = jax.jit(jax.vmap(k.step, in_axes=(None, 0, None, None)))(key, jax.tree_util.tree_map(jnp.asarray, batch),
                                                                   state, f1)
    plain = k.step(key, settings[0].as_arrays(), state, f1)
    for i, p in enumerate(settings):
        jitted = step(key, p.as_arrays(), state, f1)
        others = [("vmap", jax.tree_util.tree_map(lambda a, i=i: a[i], vm))] + ([("plain", plain)] if i == 0 else [])
        for label, got in others:
            assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(jitted)
            for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(got), jax.tree_util.tree_leaves(jitted)):
                assert a.dtype == b.dtype and a.shape == b.shape, (label, jax.tree_util.keystr(path))
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), **tol("kernel_vs_kernel"),
                                           err_msg=f"{label} vs jit, setting {i}: {jax.tree_util.keystr(path)}")
        if i == 1:
            want = R.Reference(cfg, p, HW).step(tonp(state), tonp(f1), R.step_draws(key, cfg.n_particles))
            compare_step(tonp(state), tonp(jitted[0]), tonp(jitted[1]), want, cfg)
    # the state keeps its structure and dtypes through a step
    assert jax.tree_util.tree_structure(plain[0]) == jax.tree_util.tree_structure(state)
    for a, b in zip(jax.tree_util.tree_leaves(plain[0]), jax.tree_util.tree_leaves(state)):
        assert a.dtype == b.dtype and a.shape == b.shape
