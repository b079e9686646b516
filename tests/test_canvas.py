"""Maps on canvases (kernel.canvas): the frame size is data to init / step, so frames of nearby sizes
share their compiled programs, and the padded maps give exactly the results of unpadded ones."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import appearance, kernel, presets, tracker
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.saliency import working_shape
from jaxsal.sweep import count_compilations
from jaxsal.synthetic import synthetic_clip

SMALL = dict(n_particles=24, grid=10, saliency_grid=8, gradient_grid=8, chunk=4)
CONFIGS = {
    # the default's cues (ring, contrast, correlation template, ASVM, re-detection) at a small size
    "full": presets.preset("full", **SMALL, long_side=48),
    # colour maps at a factor of 2, the shape cue, cells, the scale filter
    "cells": (TrackerConfig(**SMALL, color_cells=2, gradient_bins=6, color_long_side=48, long_side=32, ring=0.0,
                            surround=2.0, dsst_scales=7, cf_size=16), TrackerParams()),
    # the paper as printed: re-detection on every frame, and the explicit scale search
    "paper": (presets.preset("paper", **SMALL, long_side=40)[0].replace(scale_steps=3), presets.preset("paper")[1]),
}


def test_canvas_side_is_the_quarter_octave_above():
    ladder = {a << e for e in range(16) for a in (4, 5, 6, 7)}
    prev = 0
    for n in range(1, 5000):
        c = kernel.canvas_side(n)
        assert c >= n and c in ladder and c >= prev
        assert c <= max(4, 1.25 * n)
        assert kernel.canvas_side(c) == c
        prev = c


def test_canvas_covers_the_maps_and_nearby_sizes_share_it():
    config, _ = presets.preset("full")
    for hw in [(1, 1), (48, 64), (96, 128), (240, 320), (352, 624), (360, 640), (720, 1280), (1080, 1920), (2000, 37)]:
        (hc, wc), (hs, ws) = kernel.canvas(config, hw)
        (mh, mw), (sh, sw) = kernel.map_shapes(config, hw)
        assert (mh, mw) == hw  # full keeps its colour maps at the frame's resolution
        assert (sh, sw) == working_shape(*hw, config.long_side)
        assert hc >= mh and wc >= mw and hs >= sh and ws >= sw
    assert kernel.canvas(config, (352, 624)) == kernel.canvas(config, (360, 640)) == kernel.canvas(config, (384, 640))
    assert kernel.canvas(config, (360, 640)) == ((384, 640), (77, 128))  # 640x384's own maps: the bucket's largest
    assert kernel.canvas(config, (360, 640)) != kernel.canvas(config, (480, 640))


@pytest.mark.parametrize("name", ["full", "cells"])
def test_every_frame_of_a_bucket_fits_its_canvas(name):
    """The canvas of a bucket (frames whose sides round to the same canvas_side) is the largest map
    of any of its frames: each fits, and some frame fills each side."""
    config = CONFIGS[name][0]
    for hb, wb in [(64, 80), (384, 640), (768, 1280), (40, 2048)]:
        hs = [n for n in range(1, hb + 1) if kernel.canvas_side(n) == hb]
        ws = [n for n in range(1, wb + 1) if kernel.canvas_side(n) == wb]
        canvases = {kernel.canvas(config, (h, w)) for h in hs for w in ws[::7] + [ws[-1]]}
        assert len(canvases) == 1
        (hc, wc), (hsal, wsal) = canvases.pop()
        shapes = [kernel.map_shapes(config, (h, w)) for h in hs for w in ws]
        assert max(c[0] for c, _ in shapes) == hc and max(c[1] for c, _ in shapes) == wc
        assert max(s[0] for _, s in shapes) == hsal and max(s[1] for _, s in shapes) == wsal


def test_map_geometry_is_the_static_one():
    """The traced factors and sizes the step derives from ``frame_hw`` are the static functions' values."""
    for config in (CONFIGS["full"][0], CONFIGS["cells"][0]):
        geo = jax.jit(lambda hw, c=config: appearance.map_geometry(c, hw))
        for hw in [(1, 1), (7, 300), (48, 64), (97, 131), (360, 640), (1080, 1920)]:
            chw, kc, shw, ks = (np.asarray(a) for a in geo(jnp.asarray(hw)))
            (mh, mw), (sh, sw) = kernel.map_shapes(config, hw)
            assert tuple(chw) == (mh, mw) and tuple(shw) == (sh, sw)
            assert int(kc) == appearance.color_factor(config, *hw)
            assert (-(-hw[0] // int(ks)), -(-hw[1] // int(ks))) == (sh, sw)


@pytest.fixture(scope="module")
def clip():
    # 90 x 122: every canvas is larger than its map (colour 96 x 128); the target runs into the border
    return synthetic_clip(seed=4, n_frames=9, height=90, width=122, occlusion=None, jump_at=5)


@functools.cache
def _programs(config, hw, pad):
    """The kernel's jitted features / intensity / init / scan (shared by the tests: compiled once)."""
    k = kernel.build(config, hw, pad=pad)
    return k, jax.jit(k.features), jax.jit(k.intensity), jax.jit(k.init), jax.jit(k.scan)


def _run(config, params, frames, box, pad):
    _, features, intensity, init, scan = _programs(config, frames.shape[1:3], pad)
    feats = features(params, frames, intensity(frames[1]))
    first = jax.tree_util.tree_map(lambda a: a[0], feats)
    rest = jax.tree_util.tree_map(lambda a: a[1:], feats)
    state = init(jax.random.key(0), params, first, jnp.asarray(box, jnp.float32))
    keys = tracker.frame_keys(jax.random.key(1), 1, frames.shape[0] - 1)
    state, info = scan(keys, params, state, rest)
    return feats, state, info


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_padded_maps_track_exactly_as_unpadded_ones(name, clip):
    """Every state and info field (the models, the template, the scale filter, the ASVM) is the same
    bit for bit on canvases as on maps of the frame's size; the canvases hold the maps in their corner
    and zeros elsewhere, and ``crop`` gives back the unpadded maps."""
    config, params = CONFIGS[name]
    params = params.as_arrays()
    box = clip.boxes[0] + np.array([-60.0, 0.0, 0.0, 0.0])  # partly outside the frame (x = -6, w = 16)
    f_pad, s_pad, i_pad = _run(config, params, clip.frames, box, pad=True)
    f_raw, s_raw, i_raw = _run(config, params, clip.frames, box, pad=False)
    assert f_pad.bins.shape[1:] == kernel.canvas(config, clip.frames.shape[1:3])[0] != f_raw.bins.shape[1:]
    cropped = kernel.crop(config, clip.frames.shape[1:3], f_pad)
    for got, want in zip(jax.tree_util.tree_leaves(cropped), jax.tree_util.tree_leaves(f_raw), strict=True):
        np.testing.assert_array_equal(got, want)
    (hc, wc), (hs, ws) = kernel.map_shapes(config, clip.frames.shape[1:3])
    assert not np.asarray(f_pad.bins)[:, hc:].any() and not np.asarray(f_pad.bins)[:, :, wc:].any()
    assert not np.asarray(f_pad.saliency)[..., hs:, :].any() and not np.asarray(f_pad.saliency)[..., ws:].any()
    np.testing.assert_array_equal(f_pad.frame_hw, np.broadcast_to(clip.frames.shape[1:3], (clip.frames.shape[0], 2)))
    for a, b in ((s_pad._replace(prev_intensity=None), s_raw._replace(prev_intensity=None)), (i_pad, i_raw)):
        for path, got in jax.tree_util.tree_leaves_with_path(a):
            want = jax.tree_util.tree_leaves(b)[[p for p, _ in jax.tree_util.tree_leaves_with_path(b)].index(path)]
            np.testing.assert_array_equal(got, want, err_msg=jax.tree_util.keystr(path))
    np.testing.assert_array_equal(np.asarray(s_pad.prev_intensity)[:hs, :ws], s_raw.prev_intensity)
    assert box[0] < 1.0 < box[0] + box[2]


def test_a_padded_map_reads_nothing_beyond_its_corner(clip):
    """Garbage written into the canvas beyond the maps changes nothing: the step reads only the corners."""
    config, params = CONFIGS["full"]
    params = params.as_arrays()
    _, features, _, init, scan = _programs(config, clip.frames.shape[1:3], True)
    feats = features(params, clip.frames[:3])
    (hc, wc), (hs, ws) = kernel.map_shapes(config, clip.frames.shape[1:3])

    def spoil(f):
        fill = lambda x, h, w, v: x.at[..., h:, :].set(v).at[..., :, w:].set(v)
        return f._replace(bins=fill(f.bins, hc, wc, 200), saliency=fill(f.saliency, hs, ws, 1.0),
                          gray=fill(f.gray, hc, wc, 1.0))

    outs = []
    for f in (feats, spoil(feats)):
        first = jax.tree_util.tree_map(lambda a: a[0], f)
        rest = jax.tree_util.tree_map(lambda a: a[1:], f)
        state = init(jax.random.key(0), params, first, jnp.asarray(clip.boxes[0], jnp.float32))
        outs.append(scan(jax.random.split(jax.random.key(1), 2), params, state, rest)[1])
    for got, want in zip(jax.tree_util.tree_leaves(outs[1]), jax.tree_util.tree_leaves(outs[0]), strict=True):
        np.testing.assert_array_equal(got, want)


def test_frames_with_one_canvas_share_the_compiled_step():
    """Two frame sizes with the same canvas: the second compiles only its own features programs;
    a size with another canvas compiles the init and step programs again."""
    config = TrackerConfig(n_particles=17, chunk=4, grid=8, saliency_grid=6, long_side=32)  # no other test's programs
    params = TrackerParams()
    runs = {}
    for hw in [(91, 123), (93, 125), (151, 121)]:
        c = synthetic_clip(seed=1, n_frames=6, height=hw[0], width=hw[1], occlusion=None)
        with count_compilations() as n:
            _, info = tracker.track(jax.random.key(0), config, params, c.frames, c.boxes[0])
            jax.block_until_ready(info.box)
        runs[hw] = n["compiles"]
    assert kernel.canvas(config, (91, 123)) == kernel.canvas(config, (93, 125)) != kernel.canvas(config, (151, 121))
    # Each new size compiles its frame staging and features programs; one with a new canvas compiles
    # the two programs of init and the scan besides (the second size uses the first size's).
    assert runs[(151, 121)] == runs[(93, 125)] + 2, runs
    assert runs[(91, 123)] >= runs[(151, 121)], runs


def test_hand_made_features_and_a_state_of_another_size(clip):
    """Features made by hand without frame_hw (exact maps, full-resolution colour) step as before; a
    state's canvas prev_intensity feeds saliency_maps; features of a size whose maps fit neither the
    kernel's working map nor its canvas say so."""
    from jaxsal import saliency

    config, params = CONFIGS["full"]
    params = params.as_arrays()
    hw = clip.frames.shape[1:3]
    feats, state, info = _run(config, params, clip.frames, clip.boxes[0], pad=False)
    bare = feats._replace(frame_hw=None)
    _, _, _, init, scan = _programs(config, hw, False)
    first = jax.tree_util.tree_map(lambda a: a[0], bare)
    s0 = init(jax.random.key(0), params, first, jnp.asarray(clip.boxes[0], jnp.float32))
    keys = tracker.frame_keys(jax.random.key(1), 1, clip.frames.shape[0] - 1)
    _, info2 = scan(keys, params, s0, jax.tree_util.tree_map(lambda a: a[1:], bare))
    np.testing.assert_array_equal(info2.box, info.box)
    padded = _programs(config, hw, True)[0]
    canvas_state = _run(config, params, clip.frames, clip.boxes[0], pad=True)[1]
    maps, _ = saliency.saliency_maps(clip.frames[-1:], canvas_state.prev_intensity, long_side=config.long_side)
    want, _ = saliency.saliency_maps(clip.frames[-1:], state.prev_intensity, long_side=config.long_side)
    np.testing.assert_array_equal(maps.fused, want.fused)
    big = synthetic_clip(seed=1, n_frames=2, height=300, width=400, occlusion=None).frames
    with pytest.raises(ValueError, match="prev_intensity of shape"):
        padded.features(params, clip.frames[:1], jnp.zeros((150, 200)))
    with pytest.raises(ValueError, match="frames of 300x400 given to a kernel built for"):
        padded.features(params, big[:1])
