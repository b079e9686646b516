"""``jaxsal.Tracker``: the cv2.Tracker-style object over the kernel."""

import logging

import jax
import numpy as np
import pytest

import jaxsal
from jaxsal import opencv
from jaxsal.synthetic import synthetic_clip

MODE, N = "color", 16
CV = np.array([1.0, 1.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def clip():
    return synthetic_clip(seed=7, n_frames=6, height=48, width=64, occlusion=None)


def _run(tracker, frames, box):
    tracker.init(frames[0], box)
    out = [tracker.update(f) for f in frames[1:]]
    return [ok for ok, _ in out], np.array([b for _, b in out])


def test_same_boxes_as_track_bgr_and_rgb(clip):
    config, params = jaxsal.preset(MODE, n_particles=N)
    _, info = jaxsal.track(jax.random.key(3), config, params, clip.frames, clip.boxes[0])
    want = np.asarray(info.box)[1:] - CV  # OTB 1-based -> OpenCV 0-based
    bgr = np.ascontiguousarray(clip.frames[..., ::-1])
    oks, boxes = _run(jaxsal.Tracker(MODE, seed=3, n_particles=N), bgr, clip.boxes[0] - CV)
    np.testing.assert_allclose(boxes, want, atol=1e-3)  # a compiled step vs a compiled scan: round-off at most
    _, rgb_boxes = _run(jaxsal.Tracker(MODE, seed=3, rgb=True, n_particles=N), clip.frames, clip.boxes[0] - CV)
    np.testing.assert_array_equal(rgb_boxes, boxes)
    assert all(isinstance(ok, bool) for ok in oks)


def test_one_reused_frame_buffer_gives_the_same_boxes(clip):
    """cv2.VideoCapture.read(image) refills one buffer frame after frame. JAX's CPU backend reads a
    page-aligned NumPy argument in place (no copy), so update must not return before its programs
    have read the frame: overwriting the buffer right after each call changes nothing (nor does
    a non-contiguous view, which is copied)."""
    bgr = np.ascontiguousarray(clip.frames[..., ::-1])
    _, want = _run(jaxsal.Tracker(MODE, seed=3, n_particles=N), bgr, clip.boxes[0] - CV)
    t = jaxsal.Tracker(MODE, seed=3, n_particles=N)
    raw = np.zeros(bgr[0].size + 4096, np.uint8)
    off = -raw.ctypes.data % 4096
    buf = raw[off:off + bgr[0].size].reshape(bgr[0].shape)  # page-aligned: read in place
    buf[:] = bgr[0]
    t.init(buf, clip.boxes[0] - CV)
    buf[:] = 0  # init keeps its own copy too
    got = []
    for f in bgr[1:]:
        buf[:] = f
        got.append(t.update(buf)[1])
        buf[:] = 255
    np.testing.assert_array_equal(np.array(got), want)
    # an RGB view of the BGR frames (negative stride) is read as the same frames
    _, view = _run(jaxsal.Tracker(MODE, seed=3, rgb=True, n_particles=N), bgr[..., ::-1], clip.boxes[0] - CV)
    np.testing.assert_array_equal(view, want)


def test_confidence_info_and_ok_is_not_lost(clip):
    t = jaxsal.Tracker(MODE, rgb=True, n_particles=N)
    t.init(clip.frames[0], clip.boxes[0] - CV)
    assert t.confidence == 1.0 and t.info is None and t.frame_size == (48, 64)
    np.testing.assert_allclose(t.box, clip.boxes[0] - CV)
    ok, box = t.update(clip.frames[1])
    assert isinstance(ok, bool) and len(box) == 4 and all(isinstance(v, float) for v in box + t.box)
    info = t.info
    assert isinstance(info, jaxsal.Info) and info.box.shape == (4,)
    np.testing.assert_allclose(np.asarray(info.box) - CV, box, atol=1e-5)  # Info keeps OTB's boxes
    np.testing.assert_allclose(t.confidence, float(info.confidence), rtol=1e-6)
    assert ok == (not bool(info.lost))
    assert t.state.particles.shape == (N, 4)
    never = jaxsal.Tracker(MODE, rgb=True, n_particles=N, lost_below=1.0)  # confidence < 1: always lost
    never.init(clip.frames[0], clip.boxes[0] - CV)
    assert never.update(clip.frames[1])[0] is False
    always = jaxsal.Tracker(MODE, rgb=True, n_particles=N, lost_below=0.0)
    always.init(clip.frames[0], clip.boxes[0] - CV)
    assert always.update(clip.frames[1])[0] is True


def _compiles(caplog, fn):
    caplog.clear()
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        fn()
    return [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]


def test_one_compile_per_frame_size(clip, caplog):
    t = jaxsal.Tracker(MODE, rgb=True, n_particles=N)
    _run(t, clip.frames, clip.boxes[0] - CV)  # this size is compiled now (maybe by an earlier test)
    assert _compiles(caplog, lambda: _run(t, clip.frames, clip.boxes[0] - CV)) == []
    other = synthetic_clip(seed=8, n_frames=3, height=40, width=56, occlusion=None)
    before = opencv.programs.cache_info().misses
    assert _compiles(caplog, lambda: _run(t, other.frames, other.boxes[0] - CV))  # a new size compiles
    assert opencv.programs.cache_info().misses == before + 1
    assert _compiles(caplog, lambda: _run(t, other.frames, other.boxes[0] - CV)) == []
    # back to the first size, and a second Tracker of the same configuration: nothing compiles
    assert _compiles(caplog, lambda: _run(t, clip.frames, clip.boxes[0] - CV)) == []
    t2 = jaxsal.Tracker(MODE, rgb=True, seed=5, n_particles=N, lam=12.0)  # params are traced, not static
    assert _compiles(caplog, lambda: _run(t2, clip.frames, clip.boxes[0] - CV)) == []


def test_bad_inputs_are_named(clip):
    t = jaxsal.Tracker(MODE, n_particles=N)
    with pytest.raises(RuntimeError, match=r"call init\(frame, box\) before update"):
        t.update(clip.frames[0])
    with pytest.raises(RuntimeError, match="init"):
        _ = t.confidence
    box = clip.boxes[0] - CV
    with pytest.raises(ValueError, match=r"\(H, W, 3\) BGR image, got shape \(48, 64\).*cvtColor"):
        t.init(clip.frames[0][..., 0], box)
    with pytest.raises(TypeError, match="must be uint8, got float32"):
        t.init(clip.frames[0].astype(np.float32), box)
    with pytest.raises(ValueError, match="positive width and height"):
        t.init(clip.frames[0], (1, 1, 0, 5))
    with pytest.raises(ValueError, match=r"lies outside the 64x48 frame"):
        t.init(clip.frames[0], (64, 2, 5, 5))
    with pytest.raises(ValueError, match=r"must be \(x, y, w, h\), got shape \(3,\)"):
        t.init(clip.frames[0], (1, 2, 3))
    with pytest.raises(ValueError, match="finite"):
        t.init(clip.frames[0], (np.nan, 2, 3, 3))
    t.init(clip.frames[0], box)
    with pytest.raises(ValueError, match=r"frame is 56x40, but init saw 64x48: call init again"):
        t.update(np.zeros((40, 56, 3), np.uint8))
    with pytest.raises(ValueError, match="lam is NaN"):
        jaxsal.Tracker(MODE, lam=float("nan"))
    with pytest.raises(ValueError, match="velocity = 3 is above its maximum 1"):
        jaxsal.Tracker(MODE, velocity=3.0)
    with pytest.raises(ValueError, match="unknown TrackerConfig / TrackerParams field"):
        jaxsal.Tracker(MODE, lamda=1.0)
    with pytest.raises(ValueError, match="unknown preset"):
        jaxsal.Tracker("nope")
    assert "not initialised" in repr(jaxsal.Tracker(MODE))


def test_box_at_the_border_and_degenerate_frames(clip):
    t = jaxsal.Tracker(MODE, rgb=True, n_particles=N)
    t.init(np.zeros((48, 64, 3), np.uint8), (60, 44, 10, 10))  # partly outside, black frame
    for frame in (np.zeros((48, 64, 3), np.uint8), np.full((48, 64, 3), 255, np.uint8)):
        ok, box = t.update(frame)
        assert np.all(np.isfinite(box)) and box[2] > 0 and box[3] > 0 and 0.0 <= t.confidence <= 1.0
