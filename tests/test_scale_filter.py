"""The discriminative scale filter (DSST): it recovers a size change, it is inert until it learns, it plugs into the tracker."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import presets, scale_filter, tracker
from jaxsal.config import TrackerConfig
from jaxsal.synthetic import textured_image

STEP, N_ORI = 1.03, 6


@pytest.fixture(scope="module")
def scene():
    img = jnp.asarray(textured_image(3, 120, 160), jnp.float32).mean(-1) / 255.0
    box = jnp.array([80.0, 60.0, 30.0, 24.0])
    model = scale_filter.learn(scale_filter.empty(17, 16, N_ORI), img, box, step=STEP, rate=1.0, sigma=1.0, n_orientations=N_ORI)
    return img, box, model


@pytest.mark.parametrize("s", [0.9, 0.95, 1.0, 1.05, 1.1])
def test_the_peak_undoes_a_size_change(scene, s):
    img, box, model = scene
    best = jax.jit(scale_filter.best_scale, static_argnames=("step", "n_orientations"))(
        model, img, box.at[2:].multiply(s), step=STEP, reg=1e-2, n_orientations=N_ORI)
    # the size it learned, to within one scale step
    assert abs(np.log(float(best) * s)) <= np.log(STEP) + 1e-6, (s, float(best))


def test_inert_until_it_learns_and_learn_false_keeps_it(scene):
    img, box, model = scene
    empty = scale_filter.empty(17, 16, N_ORI)
    assert float(scale_filter.best_scale(empty, img, box.at[2:].multiply(1.2), step=STEP, reg=1e-2, n_orientations=N_ORI)) == 1.0
    np.testing.assert_array_equal(np.asarray(scale_filter.response(empty, img, box, step=STEP, reg=1e-2, n_orientations=N_ORI)), 0.0)
    same = scale_filter.learn(model, img, box.at[2:].multiply(1.3), step=STEP, rate=0.5, sigma=1.0, n_orientations=N_ORI, learn=False)
    for a, b in zip(same, model):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert model.num.shape == (9, 7 * 4 * 4) and model.den.shape == (9,) and bool(model.learned)  # 4 x 4 cells of 7 channels


def test_config_checks():
    with pytest.raises(ValueError, match="odd"):
        TrackerConfig(dsst_scales=4)
    with pytest.raises(ValueError, match="one of them"):
        TrackerConfig(dsst_scales=5, scale_steps=3)
    with pytest.raises(ValueError, match="multiple of 4"):
        TrackerConfig(dsst_scales=5, dsst_size=10)
    with pytest.raises(ValueError, match="dsst_step"):
        TrackerConfig(dsst_scales=5, dsst_step=1.0)


def growing_clip(n=10, growth=1.03, size=(120, 160)):
    """A textured target (26 x 20 px at first) growing by ``growth`` a frame at the centre of a textured background."""
    import cv2

    h, w = size
    bg = textured_image(5, h, w)
    tex = textured_image(11, 80, 100)
    frames, boxes = [], []
    for t in range(n):
        tw, th = 26 * growth**t, 20 * growth**t
        iw, ih = int(round(tw)), int(round(th))
        f = bg.copy()
        x0, y0 = (w - iw) // 2, (h - ih) // 2
        f[y0:y0 + ih, x0:x0 + iw] = cv2.resize(tex, (iw, ih), interpolation=cv2.INTER_AREA)
        frames.append(f)
        boxes.append([x0 + 1, y0 + 1, iw, ih])  # OTB 1-based
    return np.stack(frames), np.asarray(boxes, np.float64)


def test_tracker_with_the_scale_filter():
    """`color` (no template) with the filter on a target that grows 3 % a frame: it learns from the intensity
    map the filter asks for, the boxes stay finite, with scale_rate = 1 the size moves (whether it moves the
    right way in a tracker is for experiments/scale_filter.py to measure on real footage), and with
    scale_rate = 0 it moves nothing (the same boxes as without it)."""
    frames, gt = growing_clip()
    cfg, prm = presets.preset("color", n_particles=32, dsst_scales=33, dsst_step=1.02)
    _, on = tracker.track(jax.random.key(0), cfg, prm._replace(scale_rate=1.0), frames, gt[0])
    _, still = tracker.track(jax.random.key(0), cfg, prm._replace(scale_rate=0.0), frames, gt[0])
    _, off = tracker.track(jax.random.key(0), cfg.replace(dsst_scales=0), prm, frames, gt[0])
    assert np.all(np.isfinite(np.asarray(on.box)))
    np.testing.assert_allclose(np.asarray(still.box), np.asarray(off.box), atol=1e-3)
    assert np.max(np.abs(np.asarray(on.box)[1:, 2:] - np.asarray(off.box)[1:, 2:])) > 0.05


def test_scale_features_see_the_size_of_a_centred_target():
    """The filter alone on the growing target, centred: its estimates follow the growth (within 5 %)."""
    frames, gt = growing_clip()
    img = jnp.asarray(frames, jnp.float32).mean(-1) / 255.0
    b0 = jnp.asarray([gt[0, 0] - 1 + gt[0, 2] / 2, gt[0, 1] - 1 + gt[0, 3] / 2, gt[0, 2], gt[0, 3]], jnp.float32)
    m = scale_filter.learn(scale_filter.empty(33, 16, N_ORI), img[0], b0, step=1.02, rate=1.0, sigma=1.44, n_orientations=N_ORI)
    best = jax.jit(jax.vmap(lambda im: scale_filter.best_scale(m, im, b0, step=1.02, reg=1e-2, n_orientations=N_ORI)))(img[1:4])
    truth = gt[1:4, 2] / gt[0, 2]
    np.testing.assert_allclose(np.asarray(best), truth, rtol=0.05)


def test_scale_features_box_gradient_finite_on_empty_cells(monkeypatch):
    """A flat image makes every cell's channel vector 0: the cell normalisation's norm has a finite
    derivative there (capped sqrt), and the features are jnp.linalg.norm's."""
    f = lambda im, b: scale_filter.scale_features(im, b, n_scales=5, size=16, step=STEP, n_orientations=N_ORI)  # noqa: E731
    box = jnp.array([32.0, 32.0, 12.0, 10.0])
    flat = jnp.full((64, 64), 0.5)
    g = jax.grad(lambda b: jnp.sum(f(flat, b)))(box)
    assert bool(jnp.all(jnp.isfinite(g)))
    img = jnp.asarray(textured_image(5, 64, 64), jnp.float32).mean(-1) / 255.0
    assert bool(jnp.all(jnp.isfinite(jax.grad(lambda b: jnp.sum(f(img, b)))(box))))
    feats = f(img, box)
    monkeypatch.setattr(scale_filter, "capped_sqrt", lambda x, floor: jnp.sqrt(x))  # the plain norm's values
    np.testing.assert_array_equal(feats, f(img, box))
