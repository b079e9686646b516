"""The correlation template: localises a shifted target, learns, and reads its response like NumPy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import correlation as cf
from jaxsal.synthetic import textured_image

KW = dict(padding=2.5, n_orientations=4)
# Jitted: one program per shape, not op-by-op dispatch of every primitive (test_jit_and_vmap_agree compares the two).
learn = jax.jit(cf.learn, static_argnames=("padding", "n_orientations"))
response = jax.jit(cf.response, static_argnames=("padding", "n_orientations"))


@pytest.fixture(scope="module")
def scene():
    img = textured_image(3, 96, 128).astype(np.float32).mean(axis=-1) / 255.0
    return jnp.asarray(img)


@pytest.mark.parametrize("dx, dy", [(0, 0), (4, 0), (-3, 5), (6, -4)])
def test_response_peaks_at_the_displacement(scene, dx, dy):
    box = jnp.array([64.0, 48.0, 20.0, 16.0])
    model = learn(cf.empty(32, 4), scene, box, rate=1.0, sigma=1.0, **KW)
    moved = jnp.roll(scene, (dy, dx), axis=(0, 1))
    r = np.asarray(response(model, moved, box, reg=1e-2, **KW))
    step = 2.5 * np.array([20.0, 16.0]) / 32  # frame pixels per window pixel
    i, j = np.unravel_index(np.argmax(r), r.shape)
    d = np.array([j if j < 16 else j - 32, i if i < 16 else i - 32]) * step
    np.testing.assert_allclose(d, [dx, dy], atol=step.max() + 1e-6)
    # read at the true centre, the response is (near) its maximum
    at = float(cf.read_response(jnp.asarray(r), box, box[None, :2] + jnp.array([[dx, dy]]), 2.5)[0])
    assert at > 0.8 * r.max()


def test_unlearned_template_answers_zero_and_learn_flag(scene):
    box = jnp.array([64.0, 48.0, 20.0, 16.0])
    empty = cf.empty(16, 4)
    np.testing.assert_array_equal(response(empty, scene, box, reg=1e-2, **KW), 0.0)
    same = learn(empty, scene, box, rate=0.5, sigma=1.0, learn=False, **KW)
    assert not bool(same.learned) and float(jnp.abs(same.den).max()) == 0.0
    first = learn(empty, scene, box, rate=0.05, sigma=1.0, **KW)  # rate 1 on the first learned frame
    full = learn(empty, scene, box, rate=1.0, sigma=1.0, **KW)
    np.testing.assert_allclose(first.den, full.den, rtol=1e-6)
    half = learn(full, jnp.roll(scene, 5, axis=1), box, rate=0.5, sigma=1.0, **KW)
    other = learn(empty, jnp.roll(scene, 5, axis=1), box, rate=1.0, sigma=1.0, **KW)
    np.testing.assert_allclose(half.den, 0.5 * (full.den + other.den), rtol=1e-5)


def test_read_response_bilinear_and_outside(scene):
    rng = np.random.default_rng(0)
    r = rng.normal(size=(16, 16)).astype(np.float32)
    box = np.array([50.0, 40.0, 16.0, 12.0], np.float32)
    step = 2.5 * box[2:] / 16
    d = np.array([[0.0, 0.0], [1.25, -2.5], [-3.75, 0.5], [20.0, 0.0]], np.float32)  # window pixels; the last outside
    got = np.asarray(cf.read_response(jnp.asarray(r), jnp.asarray(box), jnp.asarray(box[:2] + d * step), 2.5))

    def ref(dx, dy):
        if max(abs(dx), abs(dy)) >= 16 / 2 - 1:
            return 0.0
        x, y = dx % 16, dy % 16
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        v = lambda a, b: r[b % 16, a % 16]
        return (v(x0, y0) * (1 - fx) * (1 - fy) + v(x0 + 1, y0) * fx * (1 - fy) + v(x0, y0 + 1) * (1 - fx) * fy
                + v(x0 + 1, y0 + 1) * fx * fy)

    np.testing.assert_allclose(got, [ref(*row) for row in d], atol=1e-5)


def test_jit_and_vmap_agree(scene):
    boxes = jnp.array([[64.0, 48.0, 20.0, 16.0], [40.0, 30.0, 24.0, 30.0]])
    learn = jax.jit(lambda b: cf.learn(cf.empty(16, 4), scene, b, rate=1.0, sigma=1.0, **KW))
    both = jax.vmap(lambda b: cf.learn(cf.empty(16, 4), scene, b, rate=1.0, sigma=1.0, **KW))(boxes)
    for i in range(2):
        one = learn(boxes[i])
        np.testing.assert_allclose(both.den[i], one.den, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(both.num[i], one.num, rtol=1e-4, atol=1e-5)
    assert bool(jnp.all(jnp.isfinite(cf.response(learn(boxes[0]), jnp.zeros((96, 128)), boxes[0], reg=1e-2, **KW))))


def test_patch_channels_box_gradient_finite_on_flat_patches(monkeypatch):
    """A window with flat regions (gx = gy = 0) has a finite derivative in the box (the gradient
    magnitude's sqrt is capped at 0; ``jaxsal tune`` differentiates the template through the box),
    and the values are plain ``sqrt``'s."""
    img = jnp.zeros((64, 64)).at[20:40, 20:40].set(1.0)
    box = jnp.array([30.0, 30.0, 10.0, 10.0])
    f = lambda b: jnp.sum(cf.patch_channels(img, b, size=32, padding=2.0, n_orientations=4))  # noqa: E731
    g = jax.grad(f)(box)
    assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.abs(g[2])) > 0  # the box's size still moves the edges
    chans = cf.patch_channels(img, box, size=32, padding=2.0, n_orientations=4)
    monkeypatch.setattr(cf, "capped_sqrt", lambda x: jnp.sqrt(x))  # the plain sqrt it replaces
    np.testing.assert_array_equal(chans, cf.patch_channels(img, box, size=32, padding=2.0, n_orientations=4))
