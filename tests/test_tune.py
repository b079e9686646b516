"""Gradient tuning (issue 16): transforms, the DIoU loss, jax.grad against central differences, the search.

One tracker shape throughout (preset ``color``, N = 8, 48x64 frames, 6 frames,
9 starts, four tuned names) so that one compiled gradient program serves every
test here and, through the persistent compilation cache, ``test_tune_cli.py``.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxsal import datasets, metrics, presets, sweep, synthetic
from jaxsal.params import PARAM_OPEN_LOW, PARAM_RANGES, TrackerParams, stack_params
from jaxsal.tune import descent, loss, transforms

NAMES = ("lam", "lam_ring", "sigma_scale", "sigma_pos")  # the CLI test's --params, in this order
N_STARTS = 2 * len(NAMES) + 1  # the centre and +-h along each name: central differences in one call
H, W, T = 48, 64, 6


def clip(seed):
    # The first frames of a long clip: the target moves a few pixels per frame (trackable), not across the frame.
    c = synthetic.synthetic_clip(seed=seed, n_frames=48, height=H, width=W, occlusion=None)
    return c.frames[:T], c.boxes[:T]


@pytest.fixture(scope="module", autouse=True)
def _persistent_cache(tmp_path_factory):
    # test_tune_cli.py's `jaxsal tune` runs compile the same programs: share them through JAX's persistent cache.
    from jax.experimental.compilation_cache import compilation_cache as cc

    prev = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    jax.config.update("jax_compilation_cache_dir", str(tmp_path_factory.getbasetemp() / "tune-xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    cc.reset_cache()
    yield
    jax.config.update("jax_compilation_cache_dir", prev[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", prev[1])
    cc.reset_cache()


@pytest.fixture(scope="module")
def setup():
    config, base = presets.preset("color", n_particles=8)
    return config, base, sweep.Programs()


# --------------------------------------------------------------------------- transforms


def test_transforms_round_trip_and_respect_ranges():
    names = [n for n in PARAM_RANGES if transforms.kind(n) != "identity"]
    base = TrackerParams()
    inside = []
    for n in names:
        low, high = PARAM_RANGES[n]
        v = float(getattr(base, n))
        if not low < v < (high if math.isfinite(high) else math.inf):  # a default on a bound: use an interior value
            v = low + 0.3 * (high - low) if math.isfinite(high) else low + 0.7
        inside.append(v)
    x = np.asarray(inside)
    u = transforms.encode(names, x)
    assert u.dtype == np.float32 and np.all(np.isfinite(u))
    np.testing.assert_allclose(np.asarray(transforms.decode(names, u)), x, rtol=2e-5, atol=1e-6)
    # Any u, however far out, decodes inside the ranges (strictly inside an open low end).
    for far in (-1e4, -30.0, -3.0, 0.0, 3.0, 30.0, 1e4):
        vals = np.asarray(transforms.decode(names, np.full((len(names),), far, np.float32)), np.float64)
        assert np.all(np.isfinite(vals)), far
        for n, v in zip(names, vals):
            low, high = PARAM_RANGES[n]
            assert low <= v <= high, (n, far, v)
            if n in PARAM_OPEN_LOW:
                assert v > low, (n, far)
    # Values on (and past) a closed bound get a finite u inside.
    lows = np.asarray([PARAM_RANGES[n][0] - 1.0 for n in names])
    u = transforms.encode(names, lows)
    assert np.all(np.isfinite(u))
    v = np.asarray(transforms.decode(names, u), np.float64)
    assert all(PARAM_RANGES[n][0] < vv for n, vv in zip(names, v))
    # Batched (starts, n) and traceable: the gradient of decode is finite and positive (monotone maps).
    g = jax.jacfwd(lambda uu: transforms.decode(names, uu))(np.zeros(len(names), np.float32))
    assert np.all(np.diag(np.asarray(g)) > 0)
    assert transforms.encode(names, np.stack([x, x])).shape == (2, len(names))
    assert transforms.kind("sigma_pos") == "log" and transforms.kind("velocity") == "logit"
    with pytest.raises(ValueError, match="unknown parameter"):
        transforms.kind("lamm")


# --------------------------------------------------------------------------- the loss


def _diou_reference(p, g):
    """DIoU loss of OTB boxes, plain Python."""
    px0, py0, px1, py1 = p[0], p[1], p[0] + p[2], p[1] + p[3]
    gx0, gy0, gx1, gy1 = g[0], g[1], g[0] + g[2], g[1] + g[3]
    iw, ih = max(0.0, min(px1, gx1) - max(px0, gx0)), max(0.0, min(py1, gy1) - max(py0, gy0))
    inter = iw * ih
    iou = inter / (p[2] * p[3] + g[2] * g[3] - inter)
    diag2 = (max(px1, gx1) - min(px0, gx0)) ** 2 + (max(py1, gy1) - min(py0, gy0)) ** 2
    dc2 = ((px0 + px1 - gx0 - gx1) / 2) ** 2 + ((py0 + py1 - gy0 - gy1) / 2) ** 2
    return 1.0 - iou + dc2 / diag2


def test_frame_loss_matches_reference_and_pulls_when_disjoint():
    rng = np.random.default_rng(0)
    p = np.concatenate([rng.uniform(0, 50, (64, 2)), rng.uniform(2, 30, (64, 2))], axis=1)
    g = np.concatenate([rng.uniform(0, 50, (64, 2)), rng.uniform(2, 30, (64, 2))], axis=1)
    want = [_diou_reference(a, b) for a, b in zip(p, g)]
    frame_loss = jax.jit(loss.frame_loss)  # one compiled program instead of many small eager ones
    np.testing.assert_allclose(np.asarray(frame_loss(p, g)), want, rtol=1e-5, atol=1e-6)
    assert abs(float(frame_loss(g[0], g[0]))) < 1e-6
    # Disjoint boxes: IoU's gradient is 0, the distance term still pulls the estimate towards the target.
    far = np.asarray([60.0, 60.0, 10.0, 10.0], np.float32)
    gt = np.asarray([1.0, 1.0, 10.0, 10.0], np.float32)
    d = np.asarray(jax.jit(jax.grad(lambda b: loss.frame_loss(b, gt)))(far))
    assert d[0] > 0 and d[1] > 0  # decreasing x, y lowers the loss
    # sequence_loss: frame 0 (the start box) and invalid ground truth (NaN, zero size) are not scored.
    boxes = np.stack([gt, far, gt, far])
    truth = np.stack([far, gt, np.full(4, np.nan, np.float32), np.asarray([0.0, 0.0, 0.0, 0.0], np.float32)])
    value, gs = jax.jit(jax.value_and_grad(lambda b: loss.sequence_loss(b, truth)))(boxes)
    np.testing.assert_allclose(float(value), _diou_reference(far, gt), rtol=1e-5)
    gs = np.asarray(gs)
    assert np.all(np.isfinite(gs)) and np.all(gs[[0, 2, 3]] == 0)


# --------------------------------------------------------------------------- gradient vs finite differences


def _central(setup, frames, boxes, h, **fixed):
    """Loss and gradient at the preset's values (with ``fixed`` untuned values) and the loss at u +- h e_i,
    all in one compiled call (the 9 rows are 9 starts of the search's program)."""
    config, base, programs = setup
    base = base._replace(**fixed)
    u0 = transforms.encode(NAMES, [[float(getattr(base, n)) for n in NAMES]])[0]
    rows = [u0]
    for i in range(len(NAMES)):
        e = np.zeros(len(NAMES), np.float32)
        e[i] = h
        rows += [u0 + e, u0 - e]
    out = descent.value_and_grad(jax.random.key(0), config, base, NAMES, frames, boxes, np.stack(rows), programs=programs)
    fd = np.asarray([(out.loss[1 + 2 * i] - out.loss[2 + 2 * i]) / (2 * h) for i in range(len(NAMES))])
    return out, fd


@pytest.mark.parametrize("seed", [1, 3])
def test_gradient_matches_central_differences(setup, seed):
    # The random choices (eq. 2's noise, the resampling offsets) are fixed by the key, and the resampling
    # ancestors by stop-gradient; a difference step of 3e-3 in u is small enough that the forward pass takes
    # the same ancestors. The target models are held (update_rate = 0): their update reads the histogram at
    # the estimate, which jumps when the estimate crosses a pixel edge; the gradient ignores such jumps.
    frames, boxes = clip(seed)
    out, fd = _central(setup, frames, boxes, 3e-3, update_rate=0.0)
    assert out.loss.shape == (N_STARTS,) and out.boxes.shape == (N_STARTS, T, 4) and out.grad.shape == (N_STARTS, 4)
    assert np.all(np.isfinite(out.grad)) and 0.0 < out.loss[0] < 0.9  # the tracker follows the target, roughly
    g = out.grad[0]
    # lam and lam_ring act only on the log-weights, hence on the weighted-mean estimate: smooth.
    for i in range(2):
        assert abs(g[i]) > 1e-3, NAMES[i]
        np.testing.assert_allclose(g[i], fd[i], rtol=0.02, atol=2e-5, err_msg=NAMES[i])
    # sigma_scale moves the boxes' sides by a few thousandths: rarely a histogram sample crosses a pixel edge.
    assert abs(g[2]) > 1e-3
    np.testing.assert_allclose(g[2], fd[2], rtol=0.1, atol=2e-5, err_msg="sigma_scale")
    # The gradient program's forward pass is the tracker's: the same boxes as the sweep for the same setting.
    config, base, _ = setup
    ref = sweep.sweep_sequence(jax.random.key(0), config, stack_params([{}], base._replace(update_rate=0.0)), frames,
                               boxes[0], block=sweep.DEFAULT_BLOCK)
    np.testing.assert_allclose(out.boxes[0], ref[0], atol=1e-3)


def test_position_gradient_matches_central_differences_on_flat_frames(setup):
    # sigma_pos moves every particle's box, and a box histogram reads pixels at floor() of its coordinates:
    # on textured frames the true loss jumps wherever a sample crosses a pixel edge, and the gradient (which
    # sees only the smooth path: positions -> weighted mean -> loss) does not match a finite difference of
    # it (see jaxsal.tune.loss). On flat frames every box has the same histogram, the loss is smooth in the
    # positions, and the two must agree: this checks the position path (eq. 2's noise, clipping, the
    # geometric-mean size, the carried cloud).
    frames, boxes = clip(2)
    flat = np.full_like(frames, 128)
    out, fd = _central(setup, flat, boxes, 3e-3, update_rate=0.0)
    for name in ("sigma_pos", "sigma_scale"):
        i = NAMES.index(name)
        assert abs(out.grad[0, i]) > 1e-4, name
        np.testing.assert_allclose(out.grad[0, i], fd[i], rtol=0.05, atol=2e-5, err_msg=name)


# --------------------------------------------------------------------------- names and starts


def test_check_names_rejects_unknown_static_and_unreachable():
    config, _ = presets.preset("color", n_particles=8)
    assert descent.check_names(config, ["lam", " sigma_pos"]) == ("lam", "sigma_pos")
    with pytest.raises(descent.TuneError, match=r"unknown parameter 'lamm' \(did you mean 'lam'\?\)"):
        descent.check_names(config, ["lamm"])
    with pytest.raises(descent.TuneError, match="n_particles is a TrackerConfig field"):
        descent.check_names(config, ["n_particles"])
    with pytest.raises(descent.TuneError, match="named twice"):
        descent.check_names(config, ["lam", "lam"])
    with pytest.raises(descent.TuneError, match="cannot reach w_color.*binned saliency map"):
        descent.check_names(config, ["lam", "w_color"])
    with pytest.raises(descent.TuneError, match="cannot reach lam_saliency.*alpha = 0"):
        descent.check_names(config, ["lam_saliency"])
    bad = loss.unreachable(config, ["lam", "resample_ess", "svm_C", "velocity"])
    assert sorted(bad) == ["resample_ess", "svm_C"] and "threshold" in bad["resample_ess"]


def test_random_starts_begin_at_base_and_stay_in_range():
    _, base = presets.preset("color", n_particles=8)
    x = descent.random_starts(3, base, NAMES, 16)
    assert x.shape == (16, len(NAMES))
    np.testing.assert_allclose(x[0], [float(getattr(base, n)) for n in NAMES])
    assert np.all(x > 0) and len({tuple(r) for r in x}) == 16
    np.testing.assert_array_equal(x, descent.random_starts(3, base, NAMES, 16))


# --------------------------------------------------------------------------- the search


def test_search_improves_loss_and_keeps_best_by_true_auc(setup):
    config, base, programs = setup
    frames, boxes = clip(1)
    seq = datasets.Sequence("c1", None, None, boxes, (), boxes[0], T)
    starts = descent.random_starts(0, base, NAMES, N_STARTS, spread=0.5)
    key = jax.random.key(0)
    _central(setup, frames, boxes, 1e-2)  # the program of the finite-difference tests (compiled there when run first)
    before = programs.stats.programs
    # sigma_pos is held (its updates masked): its gradient misses the histogram jumps that are its main effect
    # (see the flat-frame test), and on this clip Adam with it free raises the mean loss. The other three
    # have the exact gradient, and descent on them must lower the surrogate.
    mask = jnp.asarray([[1.0, 1.0, 1.0, 0.0]])  # (1, n): every start
    opt = optax.chain(optax.adam(0.1), optax.stateless(lambda g, params=None: g * mask))
    res = descent.search(key, config, base, NAMES, [seq], starts, steps=4, optimizer=opt, learning_rate=0.1,
                         load_frames=lambda s: frames, programs=programs)
    assert res.stopped is None and res.steps_done == 4 and res.losses.shape == (4, N_STARTS)
    # All 9 starts of every step ran in that one compiled call: the search compiled no program of its own.
    assert programs.stats.programs == before
    # Descent lowers the surrogate: on average over the starts by 0.02 at least, and for most of them.
    assert res.losses[-1].mean() < res.losses[0].mean() - 0.02, res.losses
    assert np.mean(res.losses[-1] < res.losses[0]) >= 2 / 3, res.losses
    held = np.asarray([[it.values["sigma_pos"], starts[it.start, 3]] for it in res.iterates])
    np.testing.assert_allclose(held[:, 0], held[:, 1], rtol=1e-5)  # the mask held it
    assert len({it.values["lam"] for it in res.iterates}) > N_STARTS  # and lam moved
    # Iterates 0..3 are scored from their step's forward pass, the last by evaluate_params; best = highest AUC.
    assert [(it.step, it.source) for it in res.iterates[::N_STARTS]] == [(k, "gradient") for k in range(4)] + [(4, "evaluate")]
    aucs = np.asarray([it.mean_auc for it in res.iterates])
    assert res.best == int(np.argmax(aucs)) and res.best_values() == res.iterates[res.best].values
    # A score taken from the gradient pass is the true OTB AUC of the tracker at that iterate.
    it = res.iterates[N_STARTS + 1]  # step 1, start 1
    ev = sweep.evaluate_params(key, config, stack_params([it.values], base), [seq], load_frames=lambda s: frames)
    np.testing.assert_allclose(it.auc, ev.auc[0], atol=0.02)
    boxes_true = sweep.sweep_sequence(key, config, stack_params([it.values], base), frames, boxes[0],
                                      block=sweep.DEFAULT_BLOCK)[0]
    np.testing.assert_allclose(it.auc[0], metrics.evaluate(boxes_true, boxes)["auc"], atol=0.02)
    # Cost: 4 gradient passes of 9 starts x 5 frames, then one scoring pass of the final iterates.
    assert res.cost.gradient_frames == 4 * N_STARTS * (T - 1) and res.cost.forward_frames == N_STARTS * (T - 1)
    assert res.best_until(res.iterates[N_STARTS - 1].cost.total(2.0), 2.0) in range(N_STARTS)
    assert res.best_until(0.0, 2.0) is None


def test_bilinear_histogram_gradient_lets_descent_move_the_positions(setup):
    # With histogram_gradient = "bilinear" a particle's box histogram has the derivative of bilinear reads
    # (jaxsal.histogram), so sigma_pos's gradient sees how moving the particles changes their weights, the
    # main way it acts. On this clip, Adam with all four names free then lowers the mean surrogate, where the
    # floor-read gradient ("none", which sees only positions -> weighted mean) raises it. The forward pass,
    # and so every box and AUC, is the same in both modes.
    config, base, programs = setup
    smooth = config.replace(histogram_gradient="bilinear")
    frames, boxes = clip(1)
    seq = datasets.Sequence("c1", None, None, boxes, (), boxes[0], T)
    starts = descent.random_starts(0, base, NAMES, N_STARTS, spread=0.5)
    key = jax.random.key(0)
    run = {}
    for name, cfg in (("none", config), ("bilinear", smooth)):
        run[name] = descent.search(key, cfg, base, NAMES, [seq], starts, steps=4, learning_rate=0.1,
                                   load_frames=lambda s: frames, programs=programs)
        assert run[name].stopped is None and np.all(np.isfinite(run[name].losses))
    a, b = run["none"], run["bilinear"]
    np.testing.assert_array_equal(a.losses[0], b.losses[0])  # step 0: the same starts, the same forward pass
    assert b.losses[-1].mean() < b.losses[0].mean() - 0.01, b.losses
    assert a.losses[-1].mean() > b.losses[-1].mean() + 0.03, (a.losses, b.losses)
    # The bilinear mode's boxes are the tracker's: an iterate's AUC from the gradient pass is the sweep's.
    it = b.iterates[N_STARTS + 2]  # step 1, start 2
    ev = sweep.evaluate_params(key, config, stack_params([it.values], base), [seq], load_frames=lambda s: frames)
    np.testing.assert_allclose(it.auc, ev.auc[0], atol=0.02)


def test_screen_top_descends_from_the_best_of_a_pool_and_resumes(setup, tmp_path):
    # screen_top: every pool row is scored first (true AUC, each counted at its own cost in pool order, step -1),
    # and the descent starts from the best screen_top of them, best first; a resumed search does not screen again.
    config, base, programs = setup
    frames, boxes = clip(3)
    seq = datasets.Sequence("c3", None, None, boxes, (), boxes[0], T)
    pool = descent.random_starts(5, base, NAMES, N_STARTS + 3, spread=0.8)
    key = jax.random.key(0)
    kw = dict(load_frames=lambda s: frames, programs=programs, screen_top=N_STARTS, checkpoint=tmp_path / "ck.json",
              learning_rate=0.1)
    with pytest.raises(descent.TuneError, match="screen_top"):
        descent.search(key, config, base, NAMES, [seq], pool, steps=1, **{**kw, "screen_top": N_STARTS + 4})
    res = descent.search(key, config, base, NAMES, [seq], pool, steps=1, **kw)
    screen = [it for it in res.iterates if it.source == "screen"]
    assert [(it.step, it.start) for it in screen] == [(-1, i) for i in range(N_STARTS + 3)]
    assert [it.cost.forward_frames for it in screen] == [(i + 1) * (T - 1) for i in range(N_STARTS + 3)]
    aucs = np.asarray([it.mean_auc for it in screen])
    top = sorted(range(len(aucs)), key=lambda i: (-aucs[i], i))[:N_STARTS]
    assert res.screened == top and top != list(range(N_STARTS))  # the pool's order is not the descent's
    step0 = [it for it in res.iterates if it.step == 0]
    assert [it.start for it in step0] == list(range(N_STARTS))
    for it, row in zip(step0, top):  # the descent's starts are the screened rows (through u: to float32 round-off)
        np.testing.assert_allclose([it.values[n] for n in NAMES], [screen[row].values[n] for n in NAMES], rtol=1e-5)
        np.testing.assert_allclose(it.auc, screen[row].auc, atol=0.02)
    assert res.iterates[res.best].mean_auc >= aucs.max()  # the best iterate may be a screened one
    assert res.cost.forward_frames == (2 * N_STARTS + 3) * (T - 1)  # the pool, then the final iterates' scoring
    more = descent.search(key, config, base, NAMES, [seq], pool, steps=2, **kw)  # resume: one more step, no new screen
    assert more.screened == top and more.steps_done == 2
    sig = lambda its: [(it.step, it.start, it.values, it.mean_auc, it.cost, it.source) for it in its]  # noqa: E731
    assert sig(more.iterates[: len(res.iterates)]) == sig(res.iterates)
    assert sum(it.source == "screen" for it in more.iterates) == N_STARTS + 3


def test_gradient_program_is_shared_by_the_frame_sizes_of_a_canvas(setup):
    """Two sequences of different sizes on one canvas (kernel.canvas) run one compiled gradient program
    (the program reads the features, not the frames), with the results a program of their own gives."""
    from jaxsal import kernel

    config, base, _ = setup
    a = synthetic.synthetic_clip(seed=5, n_frames=T, height=45, width=61, occlusion=None)
    b = synthetic.synthetic_clip(seed=6, n_frames=T, height=47, width=63, occlusion=None)
    assert kernel.canvas(config, (45, 61)) == kernel.canvas(config, (47, 63))
    u = transforms.encode(NAMES, np.array([float(getattr(base, n)) for n in NAMES], np.float32))[None]
    shared = sweep.Programs()
    ga = descent.value_and_grad(jax.random.key(0), config, base, NAMES, a.frames, a.boxes, u, programs=shared)
    n = shared.stats.programs
    gb = descent.value_and_grad(jax.random.key(0), config, base, NAMES, b.frames, b.boxes, u, programs=shared)
    assert shared.stats.programs == n + 1  # b's features program only
    own = descent.value_and_grad(jax.random.key(0), config, base, NAMES, b.frames, b.boxes, u, programs=sweep.Programs())
    for x, y in ((gb.loss, own.loss), (gb.boxes, own.boxes), (gb.grad, own.grad)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(ga.boxes, gb.boxes)
