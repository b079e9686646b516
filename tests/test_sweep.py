"""Sweeps: P configurations per compiled call, sharded over devices and processes."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxsal import sweep
from jaxsal.params import TrackerParams, stack_params
from jaxsal.presets import preset
from jaxsal.synthetic import synthetic_clip
from jaxsal.tracker import track

CFG, _ = preset("fused", n_particles=16, chunk=4, grid=10, saliency_grid=8, long_side=32)
ROWS = [{"lam": 8.0}, {"lam": 30.0, "sigma_pos": 0.1}, {"pft_sigma": 2.0}, {"svm_weight": 0.0, "lam_ring": 0.0}]
CHILD = Path(__file__).with_name("sweep_child.py")


@pytest.fixture(scope="module")
def clip():
    return synthetic_clip(seed=3, n_frames=10, height=48, width=64, occlusion=None)


@pytest.fixture(scope="module")
def swept(clip):
    return sweep.sweep_sequence(jax.random.key(5), CFG, stack_params(ROWS), clip.frames, clip.boxes[0], block=2)


def test_rows_equal_track_one_at_a_time(clip, swept):
    assert swept.shape == (len(ROWS), 10, 4)
    for i, row in enumerate(ROWS):
        _, one = track(jax.random.key(5), CFG, TrackerParams()._replace(**row), clip.frames, clip.boxes[0])
        np.testing.assert_allclose(swept[i], np.asarray(one.box), atol=2e-3, err_msg=str(row))


def test_rows_do_not_depend_on_their_block(clip, swept):
    # block=2 puts the pft_sigma=2 row alone (padded); in another order each row sits elsewhere
    # in its block, beside other rows: a row's boxes do not depend on its neighbours.
    order = [3, 1, 0, 2]
    other = sweep.sweep_sequence(jax.random.key(5), CFG, stack_params([ROWS[i] for i in order]), clip.frames, clip.boxes[0], block=2)
    np.testing.assert_array_equal(other, swept[order])
    assert not np.allclose(swept[0], swept[1])  # the settings really differ


def test_calls_group_by_feature_parameters():
    prm = stack_params([{"pft_sigma": 1.0}, {}, {"pft_sigma": 1.0}, {}, {}])
    assert [b.tolist() for b in sweep.plan(prm, 2, 1)] == [[0, 2], [1, 3], [4]]
    assert [b.tolist() for b in sweep.plan(prm, 1, 2)] == [[0, 2], [1, 3], [4]]
    assert [b.tolist() for b in sweep.plan(prm, 3, 1)] == [[0, 2], [1, 3, 4]]


def test_bad_shapes_are_refused(clip):
    with pytest.raises(ValueError, match=r"\(P,\)"):
        sweep.sweep_sequence(jax.random.key(0), CFG, TrackerParams(), clip.frames, clip.boxes[0])
    with pytest.raises(ValueError, match="NaN"):
        sweep.sweep_sequence(jax.random.key(0), CFG, stack_params([{"lam": float("nan")}]), clip.frames, clip.boxes[0])
    with pytest.raises(ValueError, match="outside"):
        sweep.sweep_sequence(jax.random.key(0), CFG, stack_params(ROWS), clip.frames, [500, 500, 10, 10])


def test_config_id_is_stable_and_distinguishes():
    key = jax.random.key(0)
    a = sweep.config_id(CFG, TrackerParams()._asdict(), key)
    assert a == sweep.config_id(CFG, dict(TrackerParams()._asdict()), key)
    assert a != sweep.config_id(CFG, TrackerParams(lam=1.0)._asdict(), key)
    assert a != sweep.config_id(CFG, TrackerParams()._asdict(), jax.random.key(1))
    assert a != sweep.config_id(preset("color")[0], TrackerParams()._asdict(), key)


def _child(*args, devices):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    env.pop("XLA_FLAGS", None)
    return subprocess.Popen([sys.executable, str(CHILD), *args, "--devices", str(devices)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait(*procs, timeout=300):
    for p in procs:
        out, _ = p.communicate(timeout=timeout)
        assert p.returncode == 0, out[-3000:]


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
    d = tmp_path_factory.mktemp("four")
    _wait(_child(str(d / "mesh4.npy"), "--also-single", str(d / "mesh1.npy"), "--also-two", str(d / "mesh2.npy"), devices=4))
    return np.load(d / "mesh4.npy"), np.load(d / "mesh1.npy"), np.load(d / "mesh2.npy")


def test_sharded_over_one_two_or_four_devices_is_bit_identical(four_devices):
    sharded, single, two = four_devices
    assert sharded.shape == (8, 10, 4) and np.all(np.isfinite(sharded))
    # Every setting runs through the same compiled per-device block: identical boxes, the correlation
    # template included (XLA once rewrote one of its divisions by a broadcast into a multiply by the
    # reciprocal in the one-device program only, up to 2e-4 px apart over 10 frames; the kernel now
    # writes the reciprocal out, so every device count runs the same arithmetic).
    np.testing.assert_array_equal(sharded, single)
    np.testing.assert_array_equal(two, single)


def test_two_processes_with_gloo_equal_one_process(tmp_path, four_devices):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    coord = ["--coordinator", f"127.0.0.1:{port}", "--processes", "2"]
    p0 = _child(str(tmp_path / "p0.npy"), *coord, "--process-id", "0", devices=2)
    p1 = _child(str(tmp_path / "p1.npy"), *coord, "--process-id", "1", devices=2)
    _wait(p0, p1)
    assert not (tmp_path / "p1.npy").exists()  # only process 0 writes
    # 2 processes x 2 devices is the same 4-device mesh as one process with 4 devices.
    np.testing.assert_array_equal(np.load(tmp_path / "p0.npy"), four_devices[0])


def test_a_data_error_on_one_process_stops_every_process_promptly(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    coord = ["--coordinator", f"127.0.0.1:{port}", "--processes", "2", "--fail-process", "1"]
    procs = [_child(str(tmp_path / f"p{i}.npy"), *coord, "--process-id", str(i), devices=1) for i in (0, 1)]
    outs = [p.communicate(timeout=120)[0] for p in procs]  # not JAX's heartbeat timeout
    for p, out in zip(procs, outs):
        assert p.returncode == 2, out[-2000:]
        assert "DataError:" in out and "frame 3 cannot be decoded" in out, out[-2000:]
    assert "process 1: clip: frame 3" in outs[0]  # process 0 names the process that failed


def test_evaluate_params_scores_stores_and_resumes(tmp_path, clip, monkeypatch):
    from jaxsal.datasets import Sequence

    seqs = [Sequence("a", None, None, clip.boxes, (), clip.boxes[0], 10),
            Sequence("b", None, None, clip.boxes[:8], (), clip.boxes[0], 8)]
    frames = {"a": clip.frames, "b": clip.frames[:8]}
    loads = []

    def load(seq):
        loads.append(seq.name)
        return frames[seq.name]

    prm = stack_params(ROWS)
    res = sweep.evaluate_params(jax.random.key(5), CFG, prm, seqs, block=2, per_frame=True, store=tmp_path, load_frames=load)
    assert res.auc.shape == (4, 2) and np.all((res.auc >= 0) & (res.auc <= 1))
    assert len(res.iou[0][0]) == 10 and len(res.iou[0][1]) == 8
    files = sorted((tmp_path / "runs").rglob("*.json"))
    assert len(files) == 8
    rec = json.loads(files[0].read_text())
    assert {"auc", "precision_20", "iou", "config", "sequence"} <= set(rec)
    # A rerun loads everything, runs nothing.
    loads.clear()
    again = sweep.evaluate_params(jax.random.key(5), CFG, prm, seqs, block=2, per_frame=True, store=tmp_path, load_frames=load)
    assert loads == [] and again.stats.programs == 0
    np.testing.assert_array_equal(again.auc, res.auc)
    # Lose one result: only that sequence's batch runs again, with identical numbers.
    (tmp_path / "runs" / "b" / f"{res.ids[3]}.json").unlink()
    third = sweep.evaluate_params(jax.random.key(5), CFG, prm, seqs, block=2, per_frame=True, store=tmp_path, load_frames=load)
    assert loads == ["b"]
    np.testing.assert_array_equal(third.auc, res.auc)
    np.testing.assert_array_equal(third.iou[3][1], res.iou[3][1])


def test_duplicates_run_once_and_stale_results_are_recomputed(tmp_path, clip):
    from jaxsal.datasets import DataError, Sequence

    seq = Sequence("a b", None, None, clip.boxes, (), clip.boxes[0], 10)  # a name that needs a safe folder
    loads = []

    def load(s):
        loads.append(s.name)
        return clip.frames

    rows = [ROWS[0], ROWS[1], dict(ROWS[0])]
    prm = stack_params(rows)
    res = sweep.evaluate_params(jax.random.key(5), CFG, prm, [seq], block=2, store=tmp_path, load_frames=load)
    assert res.stats.duplicates == 1 and res.ids[0] == res.ids[2]
    np.testing.assert_array_equal(res.auc[0], res.auc[2])
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("a_b-") and len(list(folder.iterdir())) == 2
    # Another batch size moves results by round-off: the stored ones are not reused.
    loads.clear()
    sweep.evaluate_params(jax.random.key(5), CFG, prm, [seq], block=1, store=tmp_path, load_frames=load)
    assert loads == ["a b"]
    # Edited ground truth: recomputed too.
    gt = clip.boxes.copy()
    gt[5] += 1.0
    loads.clear()
    edited = Sequence("a b", None, None, gt, (), clip.boxes[0], 10)
    sweep.evaluate_params(jax.random.key(5), CFG, prm, [edited], block=1, store=tmp_path, load_frames=load)
    assert loads == ["a b"]
    # A start box outside the frames is a DataError naming the sequence.
    far = Sequence("far", None, None, np.tile([500.0, 500.0, 10.0, 10.0], (10, 1)), (), np.array([500.0, 500.0, 10.0, 10.0]), 10)
    with pytest.raises(DataError, match="far: initial box"):
        sweep.evaluate_params(jax.random.key(5), CFG, prm, [far], load_frames=load)
