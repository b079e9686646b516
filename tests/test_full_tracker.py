"""The full tracker (issue 5): the ASVM learns inside the step, saliency re-detection, honest confidence."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxsal import appearance, boxes, kernel, metrics, tracker
from jaxsal.params import TrackerParams
from jaxsal.presets import preset
from jaxsal.sweep import count_compilations
from jaxsal.synthetic import synthetic_clip


def config_for(name, **kw):
    return preset(name, **kw)[0]


PRM = TrackerParams()
REDETECT = PRM._replace(redetect_below=0.08, redetect_margin=0.0)  # re-detection on (it is off by default)
SMALL = dict(n_particles=128, chunk=8)


def _centre_error(info, gt):
    return metrics.toolkit_frame_errors(np.asarray(info.box, np.float64), gt)["center_error"]


def test_asvm_learns_target_against_background():
    clip = synthetic_clip(seed=1, n_frames=90, height=96, width=128, occlusion=None)
    cfg = config_for("asvm", **SMALL)
    prm = PRM._replace(learn_min_conf=0.0)  # learn from every frame: test the mechanism, not the gate
    state, info = tracker.track(jax.random.key(0), cfg, prm, clip.frames[:12], clip.boxes[0])
    assert int(jnp.sum(state.svm.active)) > 0 and bool(np.all(info.learned[1:]))
    _, gated = tracker.track(jax.random.key(0), cfg, PRM._replace(learn_min_conf=1.0), clip.frames[:12], clip.boxes[0])
    assert not np.any(gated.learned)
    p = prm.as_arrays()
    k = kernel.build(cfg, clip.frames.shape[1:3])

    @jax.jit  # one program, not op-by-op dispatch of every primitive
    def svm_scores(frames, cand, models, svm_state):
        feats = jax.tree_util.tree_map(lambda a: a[1], k.features(p, frames))  # frame 11's motion, as tracked
        maps = appearance.frame_maps(cfg, p, feats, clip.frames.shape[1:3])
        return appearance.score_boxes(cfg, p, maps, cand, models, svm_state, jnp.float32(0.5))[0].svm_score

    gt = boxes.xywh_to_cxcywh(jnp.asarray(clip.boxes[11], jnp.float32))
    rng = np.random.default_rng(0)
    background = []
    while len(background) < 16:  # boxes of the target's size that do not touch it
        c = rng.uniform([10, 10], [118, 86])
        b = np.array([*c, *np.asarray(gt[2:])])
        if metrics.iou(boxes.cxcywh_to_xywh(b)[None], clip.boxes[11][None])[0] == 0:
            background.append(b)
    cand = jnp.asarray(np.vstack([np.asarray(gt)[None], np.stack(background)]), jnp.float32)
    f = np.asarray(svm_scores(clip.frames[10:12], cand, state.models, state.svm))
    assert f[0] > np.mean(f[1:]) + 0.5, f
    assert f[0] > np.percentile(f[1:], 90)


def test_redetection_recovers_a_jump_that_fused_loses():
    clip = synthetic_clip(seed=4, n_frames=120, height=96, width=128, jump_at=20, occlusion=None)
    frames, gt = clip.frames[:24], clip.boxes[:24]
    _, fused = tracker.track(jax.random.key(0), config_for("fused", **SMALL), PRM, frames, gt[0])
    _, full = tracker.track(jax.random.key(0), config_for("full", **SMALL), REDETECT, frames, gt[0])
    ef, eu = _centre_error(fused, gt), _centre_error(full, gt)
    assert np.all(ef[21:24] > 40)  # the motion model cannot follow a 64 px jump
    assert np.min(eu[21:24]) < 15  # a saliency peak on the target brought it back
    assert bool(np.any(full.redetected[20:24]))
    # An unreachable verification margin turns re-detection off: the boxes are the never-re-detect ones.
    _, strict = tracker.track(jax.random.key(0), config_for("full", **SMALL), REDETECT._replace(redetect_margin=100.0), frames, gt[0])
    _, never = tracker.track(jax.random.key(0), config_for("full", **SMALL), REDETECT._replace(redetect_below=0.0), frames, gt[0])
    assert not np.any(strict.redetected) and not np.any(never.redetected)
    np.testing.assert_array_equal(np.asarray(strict.box), np.asarray(never.box))
    assert np.all(_centre_error(never, gt)[21:24] > 40)


def test_confidence_drops_during_full_occlusion():
    clip = synthetic_clip(seed=4, n_frames=120, height=96, width=128, occlusion=(15, 22), full_occlusion=True)
    _, info = tracker.track(jax.random.key(0), config_for("full", **SMALL), PRM, clip.frames[:22], clip.boxes[0])
    conf = np.asarray(info.confidence)
    assert np.all((conf >= 0) & (conf <= 1))
    assert conf[16:22].mean() < 0.5 * conf[5:15].mean()
    assert np.mean(np.asarray(info.lost[16:22])) > np.mean(np.asarray(info.lost[5:15]))


def test_full_state_structure_and_no_recompile():
    clip = synthetic_clip(seed=2, n_frames=9, height=48, width=64, occlusion=None)
    cfg = config_for("full", n_particles=32, chunk=4, grid=12, saliency_grid=8, long_side=40)
    state = tracker.init(jax.random.key(0), cfg, PRM, clip.frames[0], clip.boxes[0], next_frame=clip.frames[1])
    new, _ = tracker.step(jax.random.key(1), cfg, PRM, state, clip.frames[1])
    assert jax.tree_util.tree_structure(new) == jax.tree_util.tree_structure(state)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(new)):
        assert a.shape == b.shape and a.dtype == b.dtype
    tracker.track(jax.random.key(0), cfg, PRM, clip.frames, clip.boxes[0])
    with count_compilations() as c:
        tracker.track(jax.random.key(3), cfg, PRM._replace(svm_weight=2.0, svm_C=3.0), clip.frames[:6], clip.boxes[0])
    assert c["compiles"] == 0


def test_svm_weight_zero_does_not_move_particles():
    """svm_weight = 0: the ASVM learns but does not change the weights, so boxes equal the fused mode's."""
    # SMALL at 96 x 128: the fused and asvm programs of the tests above, not two more compiles
    clip = synthetic_clip(seed=2, n_frames=16, height=96, width=128, occlusion=None)
    p = PRM._replace(svm_weight=0.0, learn_min_conf=0.0)  # the ASVM learns from every frame
    _, a = tracker.track(jax.random.key(0), config_for("fused", **SMALL), p, clip.frames, clip.boxes[0])
    _, b = tracker.track(jax.random.key(0), config_for("asvm", **SMALL), p, clip.frames, clip.boxes[0])
    assert bool(np.any(b.learned))  # the ASVM did learn: its weight, not its absence, is what is tested
    # the confidence differs (it includes the ASVM's view), the model-update gate uses it,
    # so compare only while both updated the same way (here: every frame)
    same = np.cumprod(np.asarray(a.updated) == np.asarray(b.updated)).astype(bool)
    assert same.sum() >= 8
    np.testing.assert_allclose(np.asarray(a.box)[same], np.asarray(b.box)[same], atol=1e-3)
