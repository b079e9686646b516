"""The cues beyond the paper: background-normalised contrast, spatial layout, the template; presets."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import appearance, kernel, presets
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.synthetic import synthetic_clip

FRAME_HW = (64, 80)


def _scene(disc=False):
    """A red square target (or a red disc, the shape the kernel's inscribed ellipse assumes) on a
    background of blue, and a red strip far from it."""
    f = np.zeros((*FRAME_HW, 3), np.uint8)
    f[...] = (30, 60, 200)
    if disc:
        yy, xx = np.mgrid[0:FRAME_HW[0], 0:FRAME_HW[1]] + 0.5
        f[(xx - 38) ** 2 + (yy - 32) ** 2 < 8**2] = (210, 30, 30)  # centre (38, 32), diameter 16
    else:
        f[24:40, 30:46] = (210, 30, 30)   # target, centre (38, 32), 16 x 16
    f[:, 70:] = (210, 30, 30)         # a same-coloured distractor strip at the right edge
    return f


def _maps_models(cfg, prm, box, disc=False):
    k = kernel.build(cfg, FRAME_HW)
    feats = jax.tree_util.tree_map(lambda a: a[0], jax.jit(k.features)(prm, _scene(disc)[None]))
    maps = appearance.frame_maps(cfg, prm, feats, FRAME_HW)
    # jitted with the maps closed over (their factors stay static): one program, not op-by-op dispatch
    return maps, jax.jit(lambda b: appearance.initial_models(cfg, maps, b))(jnp.asarray(box, jnp.float32))


def test_contrast_prefers_the_right_place_and_size():
    cfg = TrackerConfig(n_particles=8, surround=2.5, grid=16)
    prm = TrackerParams().as_arrays()
    target = [38.0, 32.0, 16.0, 16.0]
    maps, models = _maps_models(cfg, prm, target)
    boxes = jnp.asarray([target, [46.0, 32.0, 16.0, 16.0], [38.0, 32.0, 8.0, 8.0], [38.0, 32.0, 32.0, 32.0],
                         [74.0, 32.0, 8.0, 16.0]], jnp.float32)
    feats = jax.jit(lambda b: appearance.box_features(cfg, maps, b))(boxes)
    c = np.asarray(appearance.contrast(feats, models))
    assert np.argmax(c) == 0, c
    assert c[0] > c[1] and c[0] > c[2] and c[0] > c[3]   # shifted, too small, too large all score less
    # the plain histogram distance cannot tell the too-small box or the distractor from the target
    rho = np.asarray(jnp.sqrt(1 - jnp.sum(jnp.sqrt(feats.color * models.color[None]), -1)))
    assert rho[2] < 0.05 and rho[4] < 0.05


def test_background_moves_only_while_tracking_and_targets_only_when_good():
    cfg = TrackerConfig(n_particles=8, surround=2.5, grid=16, color_cells=2, gradient_bins=4)
    prm = TrackerParams().as_arrays()._replace(update_rate=jnp.float32(0.5), background_rate=jnp.float32(0.5))
    box = jnp.asarray([38.0, 32.0, 16.0, 16.0])
    maps, models = _maps_models(cfg, prm, box)
    other = jnp.asarray([30.0, 26.0, 16.0, 16.0])  # across the target's edge: other colours, other gradients
    est = jax.tree_util.tree_map(lambda a: a[0], jax.jit(lambda b: appearance.box_features(cfg, maps, b))(other[None]))
    # one compiled program for the three calls (the maps closed over: their factors stay static)
    update = jax.jit(lambda good, tracking: appearance.update_models(cfg, prm, maps, models, est, other, good, tracking))
    frozen = update(jnp.bool_(False), jnp.bool_(False))
    for a, b in zip(jax.tree_util.tree_leaves(frozen), jax.tree_util.tree_leaves(models)):
        np.testing.assert_array_equal(a, b)
    moved = update(jnp.bool_(False), jnp.bool_(True))
    np.testing.assert_array_equal(moved.color, models.color)
    assert not np.allclose(moved.background, models.background)
    learned = update(jnp.bool_(True), jnp.bool_(True))
    for name in ("color", "cells", "gradient"):
        new = np.asarray(getattr(learned, name))
        assert not np.allclose(new, getattr(models, name))
        np.testing.assert_allclose(new.sum(-1), 1.0, atol=1e-5)


@pytest.mark.parametrize("name", ["saliency", "full", "paper"])  # the others are subsets of full (compiling costs)
def test_every_preset_tracks_without_nan(name):
    # the size and config of test_full_tracker's `full` runs: the compiled programs are shared
    clip = synthetic_clip(seed=1, n_frames=7, height=96, width=128, occlusion=None)
    cfg, prm = presets.preset(name, n_particles=128, chunk=8)
    from jaxsal.tracker import track

    _, info = track(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])
    for leaf in jax.tree_util.tree_leaves(info):
        a = np.asarray(leaf)
        if a.dtype.kind == "f":
            assert np.all(np.isfinite(a[1:]))
    assert np.all((np.asarray(info.confidence) >= 0) & (np.asarray(info.confidence) <= 1))
    alpha = np.asarray(info.alpha[1:])  # eq. 10's mix: saliency alone, or both cues
    if name == "saliency":
        np.testing.assert_array_equal(alpha, 1.0)
    else:
        assert np.all((alpha > 0) & (alpha < 1))


def test_preset_overrides_and_errors():
    cfg, prm = presets.preset("full", n_particles=64, lam=3.0)
    assert cfg.n_particles == 64 and float(prm.lam) == 3.0 and cfg.cf_size > 0
    paper, pp = presets.preset("paper")
    assert paper.single_lambda and paper.ring == 0 and float(pp.redetect_below) == 1.0
    with pytest.raises(ValueError, match="unknown preset"):
        presets.preset("nope")
    with pytest.raises(ValueError, match="lamm"):
        presets.preset("color", lamm=1.0)
    with pytest.raises(ValueError, match="surround must be 0"):
        TrackerConfig(surround=0.5)


@pytest.mark.parametrize("side, direction", [(13.0, 1), (20.0, -1), (16.0, 0)])
def test_scale_search_moves_towards_the_target_size(side, direction):
    cfg = TrackerConfig(n_particles=8, surround=2.5, grid=16, scale_steps=5, scale_step=1.08)
    prm = TrackerParams().as_arrays()._replace(lam_contrast=jnp.float32(30.0))
    maps, models = _maps_models(cfg, prm, [38.0, 32.0, 16.0, 16.0], disc=True)
    search = jax.jit(lambda b: appearance.scale_search(cfg, prm, maps, b, models, None, jnp.float32(0.0)))
    best, gain = search(jnp.asarray([38.0, 32.0, side, side]))
    assert float(gain) >= 0.0
    if direction == 0:
        assert float(best) == pytest.approx(1.0)
    else:
        assert np.sign(np.log(float(best))) == direction, float(best)
