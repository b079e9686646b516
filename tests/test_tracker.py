"""The particle-filter tracker: determinism, scan vs step loop, batching, no recompiles, no NaN."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxsal import boxes, kernel, particle, tracker
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.state import Info, TrackerState
from jaxsal.sweep import count_compilations
from jaxsal.synthetic import synthetic_clip
from jaxsal.tracker import init, step, track, track_batch

CFG = TrackerConfig(n_particles=32, chunk=4, grid=12, saliency_grid=8, long_side=40)
PRM = TrackerParams()


@pytest.fixture(scope="module")
def clip():
    return synthetic_clip(seed=3, n_frames=11, height=48, width=64, occlusion=None)


def test_box_conversions_roundtrip():
    b = np.array([10.0, 20.0, 30.0, 40.0])
    c = np.asarray(boxes.xywh_to_cxcywh(b))
    np.testing.assert_allclose(c, [9.0 + 15.0, 19.0 + 20.0, 30.0, 40.0])
    np.testing.assert_allclose(boxes.cxcywh_to_xywh(c), b)
    np.testing.assert_allclose(boxes.cv_to_xywh(boxes.xywh_to_cv(b)), b)
    np.testing.assert_allclose(boxes.xywh_to_cv(b), [9.0, 19.0, 30.0, 40.0])


def test_same_key_same_boxes_and_other_key_differs(clip):
    _, a = track(jax.random.key(0), CFG, PRM, clip.frames, clip.boxes[0])
    _, b = track(jax.random.key(0), CFG, PRM, clip.frames, clip.boxes[0])
    _, c = track(jax.random.key(1), CFG, PRM, clip.frames, clip.boxes[0])
    np.testing.assert_array_equal(a.box, b.box)
    assert not np.allclose(np.asarray(a.box[1:]), np.asarray(c.box[1:]))
    np.testing.assert_allclose(a.box[0], clip.boxes[0], atol=1e-4)
    assert a.box.shape == (11, 4)


def test_scan_equals_python_step_loop(clip):
    key = jax.random.key(5)
    _, info = track(key, CFG, PRM, clip.frames, clip.boxes[0])
    keys = tracker.frame_keys(key, 0, len(clip.frames))
    state = init(keys[0], CFG, PRM, clip.frames[0], clip.boxes[0], next_frame=clip.frames[1])
    boxes = [np.asarray(clip.boxes[0], np.float32)]
    for t in range(1, len(clip.frames)):
        state, inf = step(keys[t], CFG, PRM, state, clip.frames[t])
        boxes.append(np.asarray(inf.box))
    np.testing.assert_allclose(np.stack(boxes), info.box, atol=2e-3)


def test_chunking_does_not_change_boxes(clip):
    _, a = track(jax.random.key(2), CFG, PRM, clip.frames, clip.boxes[0])
    other = CFG.replace(chunk=3)
    _, b = track(jax.random.key(2), other, PRM, clip.frames, clip.boxes[0])
    np.testing.assert_allclose(a.box, b.box, atol=2e-3)
    # frames arriving one at a time, or in uneven chunks, give the same boxes
    _, c = track(jax.random.key(2), CFG, PRM, iter(list(clip.frames)), clip.boxes[0])
    np.testing.assert_array_equal(a.box, c.box)
    _, d = track(jax.random.key(2), CFG, PRM, [clip.frames[:1], clip.frames[1:6], clip.frames[6:]], clip.boxes[0])
    np.testing.assert_array_equal(a.box, d.box)


def test_kernel_traces_under_jit_vmap_and_scan(clip):
    """The public kernel is pure: its init and step jit, vmap over settings and scan."""
    k = kernel.build(CFG, clip.frames.shape[1:3])
    prm = PRM.as_arrays()
    feats = jax.jit(k.features)(prm, clip.frames, None)
    f0 = jax.tree_util.tree_map(lambda a: a[0], feats)
    rest = jax.tree_util.tree_map(lambda a: a[1:], feats)
    state = jax.jit(k.init)(jax.random.key(0), prm, f0, jnp.asarray(clip.boxes[0], jnp.float32))
    keys = tracker.frame_keys(jax.random.key(1), 1, len(clip.frames) - 1)
    _, info = jax.jit(k.scan)(keys, prm, state, rest)
    s, i = state, None
    for t in range(len(clip.frames) - 1):
        s, i = jax.jit(k.step)(keys[t], prm, s, jax.tree_util.tree_map(lambda a, t=t: a[t], rest))
    np.testing.assert_allclose(info.box[-1], i.box, atol=2e-3)
    lams = jnp.asarray([8.0, 30.0])
    batch = jax.tree_util.tree_map(lambda v: jnp.full((2,), v), prm)._replace(lam=lams)
    bstate = jax.jit(jax.vmap(k.init, in_axes=(None, 0, None, None)))(jax.random.key(0), batch, f0, clip.boxes[0])
    _, binfo = jax.jit(jax.vmap(k.scan, in_axes=(None, 0, 0, None)))(keys, batch, bstate, rest)
    assert binfo.box.shape == (2, len(clip.frames) - 1, 4)
    _, one = jax.jit(k.scan)(keys, prm._replace(lam=lams[1]), jax.jit(k.init)(jax.random.key(0), prm._replace(lam=lams[1]), f0, clip.boxes[0]), rest)
    np.testing.assert_allclose(binfo.box[1], one.box, atol=2e-3)
    # the frame-0 info matches what track reports
    info0 = kernel.initial_info(CFG, state)
    np.testing.assert_allclose(info0.box, clip.boxes[0], atol=1e-4)


def test_several_targets_in_one_call_equal_separate_runs(clip):
    """(K, 4) start boxes: one compiled call, target k keyed fold_in(key, k), as K separate runs."""
    key = jax.random.key(8)
    starts = np.stack([clip.boxes[0], clip.boxes[0] + [6.0, 4.0, 0.0, 0.0], [2.0, 2.0, 12.0, 10.0]])
    state, info = track(key, CFG, PRM, clip.frames, starts)
    assert info.box.shape == (3, len(clip.frames), 4) and state.particles.shape == (3, CFG.n_particles, 4)
    for k, keyk in enumerate(tracker.target_keys(key, 3)):
        _, one = track(keyk, CFG, PRM, clip.frames, starts[k])
        np.testing.assert_allclose(info.box[k], one.box, atol=2e-3)
    with pytest.raises(ValueError, match="target 1: box"):
        track(key, CFG, PRM, clip.frames, np.stack([clip.boxes[0], [500.0, 500.0, 5.0, 5.0]]))


def test_state_structure_and_dtypes_unchanged(clip):
    state = init(jax.random.key(0), CFG, PRM, clip.frames[0], clip.boxes[0])
    new, info = step(jax.random.key(1), CFG, PRM, state, clip.frames[1])
    assert isinstance(new, TrackerState) and isinstance(info, Info)
    assert jax.tree_util.tree_structure(new) == jax.tree_util.tree_structure(state)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(new)):
        assert a.shape == b.shape and a.dtype == b.dtype
    assert int(new.t) == 1


def test_no_recompilation_on_second_call(clip):
    track(jax.random.key(0), CFG, PRM, clip.frames, clip.boxes[0])
    # same shapes, different T, different params values and key: nothing new to compile
    with count_compilations() as c:
        track(jax.random.key(9), CFG, PRM._replace(lam=33.0, sigma_pos=0.2), clip.frames[:7], clip.boxes[0])
    assert c["compiles"] == 0
    with count_compilations() as c:  # the counter counts (a small new program, not a tracker's 5 s compile)
        jax.jit(lambda x: x * 3 + 1)(np.arange(5.0))
    assert c["compiles"] > 0


def test_batch_equals_one_at_a_time(clip):
    lams = [10.0, 40.0]
    batch = TrackerParams(*(jnp.full((2,), v, jnp.float32) for v in PRM))._replace(lam=jnp.asarray(lams))
    _, ib = track_batch(jax.random.key(7), CFG, batch, clip.frames, clip.boxes[0])
    assert ib.box.shape == (2, 11, 4)
    for i, lam in enumerate(lams):
        _, one = track(jax.random.key(7), CFG, PRM._replace(lam=lam), clip.frames, clip.boxes[0])
        np.testing.assert_allclose(ib.box[i], one.box, atol=2e-3)


def test_fused_mode_mixes_both_cues(clip):
    # eq. 10's alpha strictly between the cues; the pure modes' alpha (0 for colour, 1 for saliency)
    # is checked where those programs are compiled anyway (test_tracks_the_synthetic_target,
    # test_appearance.py::test_every_preset_tracks_without_nan)
    _, info = track(jax.random.key(0), CFG, PRM, clip.frames[:5], clip.boxes[0])
    alpha = np.asarray(info.alpha[1:])
    assert np.all((alpha > 0) & (alpha < 1))


def test_tracks_the_synthetic_target():
    clip = synthetic_clip(seed=1, n_frames=90, height=96, width=128, occlusion=None)
    frames, gt = clip.frames[:30], clip.boxes[:30]
    cfg = TrackerConfig(n_particles=128, chunk=8, likelihood="color")
    _, info = track(jax.random.key(0), cfg, PRM, frames, gt[0])
    from jaxsal.metrics import evaluate

    ev = evaluate(np.asarray(info.box, np.float64), gt)
    assert ev["precision_20"] > 0.9 and ev["auc"] > 0.4
    np.testing.assert_array_equal(np.asarray(info.alpha[1:]), 0.0)  # the colour mode: eq. 10's alpha is 0


_frame_kind = st.sampled_from(["black", "white", "noise", "const"])


@settings(max_examples=12, deadline=None)
@given(_frame_kind, st.floats(1, 60), st.floats(1, 44), st.floats(0.5, 70), st.floats(0.5, 50), st.integers(0, 1000))
def test_no_nan_no_degenerate_box(kind, x, y, w, h, seed):
    rng = np.random.default_rng(seed)
    shape = (6, 48, 64, 3)
    frames = {"black": np.zeros(shape, np.uint8), "white": np.full(shape, 255, np.uint8),
              "noise": rng.integers(0, 256, shape, dtype=np.uint8), "const": np.full(shape, 97, np.uint8)}[kind]
    _, info = track(jax.random.key(seed), CFG, PRM, frames, (x, y, w, h))
    for leaf in (info.box, info.confidence, info.rho_color, info.rho_saliency, info.alpha[1:], info.ess[1:]):
        assert np.all(np.isfinite(np.asarray(leaf)))
    b = np.asarray(info.box[1:])
    assert np.all(b[:, 2:] > 0)
    # at least part of every box stays in the frame
    assert np.all((b[:, 0] - 1 < 64) & (b[:, 1] - 1 < 48) & (b[:, 0] - 1 + b[:, 2] > 0) & (b[:, 1] - 1 + b[:, 3] > 0))
    assert np.all((np.asarray(info.confidence) >= 0) & (np.asarray(info.confidence) <= 1))


@pytest.mark.parametrize("box, match", [((1, 1, 0, 5), "positive width"), ((100, 1, 5, 5), "outside"), ((np.nan, 1, 5, 5), "finite"),
                                        ((1, 2, 3), "shape")])
def test_bad_boxes(clip, box, match):
    with pytest.raises(ValueError, match=match):
        track(jax.random.key(0), CFG, PRM, clip.frames, box)


def test_bad_frames_and_params(clip):
    with pytest.raises(ValueError, match=r"\(T, H, W, 3\)"):
        track(jax.random.key(0), CFG, PRM, clip.frames[..., 0], clip.boxes[0])
    with pytest.raises(TypeError, match="uint8"):
        track(jax.random.key(0), CFG, PRM, clip.frames.astype(np.int32), clip.boxes[0])
    with pytest.raises(ValueError, match="lam is NaN"):
        track(jax.random.key(0), CFG, PRM._replace(lam=float("nan")), clip.frames, clip.boxes[0])
    with pytest.raises(ValueError, match="likelihood"):
        TrackerConfig(likelihood="nope")
    with pytest.raises(ValueError, match="sigma_pos = -1 is below its minimum"):
        track(jax.random.key(0), CFG, PRM._replace(sigma_pos=-1.0), clip.frames, clip.boxes[0])
    with pytest.raises(ValueError, match=r"configuration 1\): lam is NaN"):
        track_batch(jax.random.key(0), CFG, PRM._replace(lam=np.array([1.0, np.nan])), clip.frames, clip.boxes[0])
    with pytest.raises(ValueError, match="n_particles"):
        TrackerConfig(n_particles=0)
    with pytest.raises(ValueError, match=r"shape \(P,\)"):
        track_batch(jax.random.key(0), CFG, PRM, clip.frames, clip.boxes[0])


# --------------------------------------------------------------------------- recorded particles

REC = CFG.replace(record_particles=True)
# Resample on every frame, so a cloud recorded after resampling would not average to the estimate.
RESAMPLE_ALWAYS = PRM._replace(resample_ess=1.0)


def _weighted_mean_boxes(particles, weights):
    """``(T, N, 4)`` cxcywh boxes and ``(T, N)`` weights -> the ``(T, 4)`` OTB box of ``particle.estimate``."""
    p, w = np.asarray(particles, np.float64), np.asarray(weights, np.float64)
    cx, cy = (w * p[..., 0]).sum(-1), (w * p[..., 1]).sum(-1)
    bw, bh = np.exp((w * np.log(p[..., 2])).sum(-1)), np.exp((w * np.log(p[..., 3])).sum(-1))
    return np.stack([cx + 1 - bw / 2, cy + 1 - bh / 2, bw, bh], axis=-1)


def test_particles_are_not_recorded_by_default(clip):
    assert CFG.record_particles is False
    _, info = track(jax.random.key(0), CFG, PRM, clip.frames[:5], clip.boxes[0])
    assert info.particles is None and info.particle_weights is None
    state = init(jax.random.key(0), CFG, PRM, clip.frames[0], clip.boxes[0])
    _, one = step(jax.random.key(1), CFG, PRM, state, clip.frames[1])
    assert one.particles is None and one.particle_weights is None
    with pytest.raises(TypeError, match="record_particles"):
        TrackerConfig(record_particles="yes")
    assert hash(REC) != hash(CFG) and REC != CFG


def test_recorded_particles_average_to_the_estimate(clip):
    key = jax.random.key(6)
    _, plain = track(key, CFG, RESAMPLE_ALWAYS, clip.frames, clip.boxes[0])
    _, info = track(key, REC, RESAMPLE_ALWAYS, clip.frames, clip.boxes[0])
    t, n = len(clip.frames), REC.n_particles
    assert info.particles.shape == (t, n, 4) and info.particle_weights.shape == (t, n)
    # recording changes nothing the tracker computes
    np.testing.assert_array_equal(plain.box, info.box)
    np.testing.assert_array_equal(plain.confidence, info.confidence)
    w = np.asarray(info.particle_weights)
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-5)
    assert np.all(np.asarray(info.ess[1:]) < n)  # so every frame resampled
    # frame t's cloud is the one whose weighted mean is frame t's estimate (before resampling)
    np.testing.assert_allclose(_weighted_mean_boxes(info.particles, w)[1:], info.box[1:], atol=1e-3)
    # frame 0: init's cloud, equally weighted
    state0 = init(tracker.frame_keys(key, 0, 1)[0], REC, RESAMPLE_ALWAYS, clip.frames[0], clip.boxes[0], next_frame=clip.frames[1])
    np.testing.assert_allclose(info.particles[0], particle.boxes_from_states(state0.particles), atol=1e-5)
    np.testing.assert_allclose(w[0], 1.0 / n, rtol=1e-5)
    # step records the same
    _, one = step(jax.random.key(1), REC, RESAMPLE_ALWAYS, state0, clip.frames[1])
    assert one.particles.shape == (n, 4) and one.particle_weights.shape == (n,)
    np.testing.assert_allclose(_weighted_mean_boxes(one.particles[None], one.particle_weights[None])[0], one.box, atol=1e-3)


def test_recorded_particles_in_a_batch(clip):
    frames = clip.frames[:6]
    batch = TrackerParams(*(jnp.full((2,), v, jnp.float32) for v in PRM))._replace(lam=jnp.asarray([10.0, 40.0]))
    _, ib = track_batch(jax.random.key(3), REC, batch, frames, clip.boxes[0])
    assert ib.particles.shape == (2, 6, 32, 4) and ib.particle_weights.shape == (2, 6, 32)
    _, one = track(jax.random.key(3), REC, PRM._replace(lam=40.0), frames, clip.boxes[0])
    np.testing.assert_allclose(ib.particles[1], one.particles, atol=2e-3)
    np.testing.assert_allclose(_weighted_mean_boxes(ib.particles, ib.particle_weights)[:, 1:], ib.box[:, 1:], atol=1e-3)


def test_a_failing_source_yields_every_frame_before_the_failure(clip):
    def camera():
        yield from clip.frames[:7]
        raise RuntimeError("camera unplugged")

    got = []
    with pytest.raises(RuntimeError, match="unplugged"):
        for seg in tracker.track_chunks(jax.random.key(0), CFG, PRM, camera(), clip.boxes[0]):
            got.append(seg)
    assert [s.start for s in got] == [0, 1, 4] and sum(s.frames.shape[0] for s in got) == 7
    _, whole = track(jax.random.key(0), CFG, PRM, clip.frames[:7], clip.boxes[0])
    np.testing.assert_array_equal(np.concatenate([s.info.box for s in got]), whole.box)


def test_run_sequence_times_include_a_slow_callback(clip):
    # The next chunk runs while on_segment does; timing each chunk from the callback's end counted
    # only what the callback did not hide (jaxsal demo printed 8821 FPS). Chunks are timed from the
    # previous chunk's arrival, so a 0.3 s callback per segment bounds the rate.
    from jaxsal.runner import run_sequence

    seen = []

    def slow(seg):
        seen.append(seg.start)
        time.sleep(0.3)

    res = run_sequence(jax.random.key(0), CFG, PRM, clip.frames, clip.boxes[0], on_segment=slow)
    assert len(seen) >= 3
    assert float(np.sum(res.frame_times)) >= 0.3 * (len(seen) - 1) - 1e-3
    assert res.fps <= (len(clip.frames) - 1) / (0.3 * (len(seen) - 2))
