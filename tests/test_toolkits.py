"""The toolkit adapters through the real packages: got10k's experiments, and a TraX client
(vot-trax) talking to ``jaxsal trax`` as a real subprocess. Tiny generated data only."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from jaxsal import datasets, metrics
from jaxsal.synthetic import synthetic_clip

CONFIG = dict(n_particles=16)
MODE = "color"


def _write_seq(folder, frames, boxes, *, gt_name="groundtruth_rect.txt", img="img", digits=4):
    (folder / img).mkdir(parents=True, exist_ok=True)
    for t, f in enumerate(frames):
        assert cv2.imwrite(str(folder / img / f"{t + 1:0{digits}d}.jpg"), f[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    (folder / gt_name).write_text("".join(f"{x:g},{y:g},{w:g},{h:g}\n" for x, y, w, h in boxes))


@pytest.fixture(scope="module")
def otb_root(tmp_path_factory):
    """An OTB-2013-layout folder: two tiny sequences under OTB names, Jogging with two targets,
    and an empty folder for every other OTB-2013 name (so got10k finds nothing to download)."""
    pytest.importorskip("got10k")
    from got10k.datasets import OTB

    root = tmp_path_factory.mktemp("otb")
    for name in OTB._OTB__otb13_seqs:
        (root / name).mkdir()
    for seed, name in ((1, "Couple"), (2, "Girl")):
        clip = synthetic_clip(seed=seed, n_frames=5, height=48, width=64, occlusion=None)
        _write_seq(root / name, clip.frames, clip.boxes)
    clip = synthetic_clip(seed=3, n_frames=4, height=48, width=64, occlusion=None)
    _write_seq(root / "Jogging", clip.frames, clip.boxes, gt_name="groundtruth_rect.1.txt")
    (root / "Jogging" / "groundtruth_rect.2.txt").write_text("".join(
        f"{x + 2:g},{y + 1:g},{w:g},{h:g}\n" for x, y, w, h in clip.boxes))
    return root


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "cache"))


# --------------------------------------------------------------------------- got10k
def test_got10k_experiment_otb_run_and_report(otb_root, tmp_path):
    from got10k.experiments import ExperimentOTB

    from jaxsal.toolkits.got10k import JaxsalTracker

    tracker = JaxsalTracker(MODE, **CONFIG)
    assert tracker.name == f"jaxsal-{MODE}" and tracker.is_deterministic
    e = ExperimentOTB(str(otb_root), version=2013, result_dir=str(tmp_path / "results"),
                      report_dir=str(tmp_path / "reports"))
    assert sorted(e.dataset.seq_names) == ["Couple", "Girl", "Jogging.1", "Jogging.2"]
    e.run(tracker)
    perf = e.report([tracker.name])[tracker.name]
    assert (tmp_path / "reports" / "OTB2013" / tracker.name / "success_plots.png").is_file()
    # the same boxes scored by jaxsal.metrics (OTB's rules): the same AUC (every GT value > 0 here)
    for got_name, ours in (("Couple", "Couple"), ("Girl", "Girl"), ("Jogging.1", "Jogging-1")):
        boxes = np.loadtxt(tmp_path / "results" / "OTB2013" / tracker.name / f"{got_name}.txt", delimiter=",")
        seq = datasets.load_sequence(otb_root / ours.split("-")[0], int(ours[-1]) if "-" in ours else None)
        ev = metrics.evaluate(boxes, seq.groundtruth)
        np.testing.assert_allclose(perf["seq_wise"][got_name]["success_score"], ev["auc"], atol=1e-12)
        np.testing.assert_allclose(perf["seq_wise"][got_name]["precision_score"], ev["precision_20"], atol=1e-12)


def test_got10k_streamed_track_is_jaxsal_eval_and_frame_by_frame_agrees(otb_root, tmp_path):
    import jax

    from jaxsal.presets import preset
    from jaxsal.runner import run_sequence
    from jaxsal.toolkits.got10k import JaxsalTracker, experiment_otb

    e = experiment_otb(otb_root, result_dir=str(tmp_path / "r"), report_dir=str(tmp_path / "p"), quiet=True)
    assert e.dataset.seq_names == ["Couple", "Girl", "Jogging-1", "Jogging-2"]  # no download, jaxsal's names
    img_files, anno = e.dataset["Girl"]
    tracker = JaxsalTracker(MODE, **CONFIG)
    boxes, times = tracker.track(img_files, anno[0])
    seq = datasets.load_sequence(otb_root / "Girl")
    config, params = preset(MODE, **CONFIG)
    ref = run_sequence(jax.random.key(0), config, params, seq, seq.init_box)  # what jaxsal eval runs
    np.testing.assert_array_equal(boxes[1:], ref.boxes[1:])
    assert times.shape == (5,)
    # frame by frame (init / update) on the same decoded frames: the same boxes up to round-off
    frames = datasets.load_frames(seq)
    tracker.init(frames[0], anno[0])
    fbf = np.stack([tracker.update(f) for f in frames[1:]])
    np.testing.assert_allclose(fbf, boxes[1:], atol=1e-3)
    # the toolkit's own loop (PIL images) runs through init / update
    slow = JaxsalTracker(MODE, streamed=False, **CONFIG)
    b2, t2 = slow.track(img_files, anno[0])
    assert b2.shape == (5, 4) and np.isfinite(b2).all() and t2.shape == (5,)


def test_got10k_experiment_on_a_got10k_val_folder(tmp_path):
    """ExperimentGOT10k on a generated GOT-10k val split: its AO leaves out the frames whose
    cover is 0, exactly the frames jaxsal gives NaN ground truth rows."""
    pytest.importorskip("got10k")
    from got10k.experiments import ExperimentGOT10k

    from jaxsal.toolkits.got10k import JaxsalTracker

    val = tmp_path / "got" / "val"
    clip = synthetic_clip(seed=4, n_frames=6, height=48, width=64, occlusion=None)
    seq_dir = val / "GOT-10k_Val_000001"
    _write_seq(seq_dir, clip.frames, clip.boxes, gt_name="groundtruth.txt", img=".", digits=8)
    cover = [8, 8, 0, 5, 8, 0]
    (seq_dir / "cover.label").write_text("".join(f"{c}\n" for c in cover))
    (seq_dir / "absence.label").write_text("".join(f"{int(c == 0)}\n" for c in cover))
    (seq_dir / "cut_by_image.label").write_text("0\n" * 6)
    (seq_dir / "meta_info.ini").write_text("[METAINFO]\nresolution: (64, 48)\n")
    (val / "list.txt").write_text("GOT-10k_Val_000001\n")
    tracker = JaxsalTracker(MODE, **CONFIG)
    e = ExperimentGOT10k(str(tmp_path / "got"), subset="val", result_dir=str(tmp_path / "r"),
                         report_dir=str(tmp_path / "p"))
    e.run(tracker)
    perf = e.report([tracker.name])[tracker.name]
    boxes = np.loadtxt(tmp_path / "r" / "GOT-10k" / tracker.name / "GOT-10k_Val_000001" / "GOT-10k_Val_000001_001.txt",
                       delimiter=",")
    s = datasets.load_sequence(seq_dir)
    keep = ~np.isnan(s.groundtruth).any(axis=1)
    keep[0] = False  # GOT-10k scores frames 2..T
    ours = metrics.iou(boxes[keep], s.groundtruth[keep])  # boxes inside the frame: no clipping to matter
    np.testing.assert_allclose(perf["overall"]["ao"], np.mean(np.clip(ours, 0, 1)), atol=1e-6)


# --------------------------------------------------------------------------- TraX
def _frames_on_disk(tmp_path, n=5):
    clip = synthetic_clip(seed=5, n_frames=n, height=48, width=64, occlusion=None)
    paths = []
    for t, f in enumerate(clip.frames):
        p = tmp_path / f"{t:08d}.png"
        cv2.imwrite(str(p), f[..., ::-1])
        paths.append(p)
    return paths, clip.boxes - np.array([1.0, 1.0, 0.0, 0.0])  # VOT's 0-based boxes


def _server(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAXSAL_CACHE=str(tmp_path / "cache"))
    err = open(tmp_path / "server.stderr", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "jaxsal.cli", "trax", "--mode", MODE, "--particles", "16"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, env=env, bufsize=0)
    return proc, err


def test_trax_server_as_a_subprocess(tmp_path):
    trax = pytest.importorskip("trax")
    from trax import FileImage, Polygon, Rectangle
    from trax.client import Client

    from jaxsal import Tracker

    paths, boxes = _frames_on_disk(tmp_path)
    proc, err = _server(tmp_path)
    try:
        log = []  # the VOT toolkit always passes a log callback (vot-trax 4.0.2 needs one)
        client = Client(stream=(proc.stdin.fileno(), proc.stdout.fileno()), log=log.append)  # as the toolkit connects
        assert client.tracker_name == "jaxsal"
        x, y, w, h = boxes[0]
        poly = Polygon.create([(x, y), (x + w, y), (x + w, y + h), (x, y + h)])  # VOT gives polygons
        objects, _ = client.initialize({"color": FileImage.create(str(paths[0]))}, [(poly, {})], {})
        np.testing.assert_allclose(objects[0][0].bounds(), boxes[0], atol=1e-4)
        got = []
        for p in paths[1:]:
            objects, _ = client.frame({"color": FileImage.create(str(p))}, {}, [])  # as vot-toolkit calls it
            region, props = objects[0]
            assert region.type == trax.Region.RECTANGLE and 0.0 <= float(props["confidence"]) <= 1.0
            got.append(region.bounds())
        # a second session on a rectangle: re-initialises
        objects, _ = client.initialize({"color": FileImage.create(str(paths[0]))},
                                       [(Rectangle.create(*boxes[0]), {})], {})
        np.testing.assert_allclose(objects[0][0].bounds(), boxes[0], atol=1e-4)
        # a multi-object session (VOTS): one tracker per object, the first the same as alone
        other = boxes[0] + np.array([4.0, 2.0, 0.0, 0.0])
        objects, _ = client.initialize({"color": FileImage.create(str(paths[0]))},
                                       [(poly, {}), (Rectangle.create(*other), {})], {})
        assert len(objects) == 2
        np.testing.assert_allclose(objects[1][0].bounds(), other, atol=1e-4)
        objects, _ = client.frame({"color": FileImage.create(str(paths[1]))}, {}, [])
        assert len(objects) == 2
        np.testing.assert_allclose(objects[0][0].bounds(), got[0], atol=1e-4)
        client.quit()
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdin.close()
        proc.stdout.close()
        err.close()
    # the same tracker in-process on the same files (OpenCV's BGR): the same boxes
    ref = Tracker(MODE, **CONFIG)
    ref.init(cv2.imread(str(paths[0])), boxes[0])
    want = [ref.update(cv2.imread(str(p)))[1] for p in paths[1:]]
    np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-3)  # TraX sends float32


def test_trax_mask_is_converted_and_a_bad_image_ends_the_session_with_its_reason(tmp_path):
    pytest.importorskip("trax")
    from trax import FileImage, Mask, TraxException
    from trax.client import Client

    paths, _ = _frames_on_disk(tmp_path, n=2)
    proc, err = _server(tmp_path)
    try:
        client = Client(stream=(proc.stdin.fileno(), proc.stdout.fileno()), log=[].append)
        # the server accepts rectangles and polygons: libtrax's client converts a mask to one of them
        mask = Mask.create(np.ones((4, 5), np.uint8), x=3, y=3)
        objects, _ = client.initialize({"color": FileImage.create(str(paths[0]))}, [(mask, {})], {})
        x, y, w, h = objects[0][0].bounds()
        assert 2 <= x <= 3 and 2 <= y <= 3 and 4 <= w <= 6 and 3 <= h <= 5
        with pytest.raises(TraxException, match="jaxsal: .*nowhere.png: cannot read the image"):
            client.frame({"color": FileImage.create(str(tmp_path / "nowhere.png"))}, {}, [])
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdin.close()
        proc.stdout.close()
        err.close()
    assert "Traceback" not in Path(tmp_path / "server.stderr").read_text(errors="replace")


def test_trax_command_without_the_package(monkeypatch, capsys):
    from jaxsal.cli import main

    monkeypatch.setitem(sys.modules, "trax", None)  # import trax raises ImportError
    assert main(["trax", "--mode", MODE]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'jaxsal[trax]'" in err[0]


def test_trax_bad_parameters_fail_before_the_handshake(capsys):
    from jaxsal.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["trax", "--param", "velocity=7"])
    assert exc.value.code == 2
    assert "velocity = 7 is above its maximum 1" in capsys.readouterr().err


def test_toolkits_are_not_imported_by_jaxsal():
    code = "import sys, jaxsal; print(json.dumps([m for m in ('got10k', 'trax', 'jaxsal.toolkits') if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", "import json; " + code], capture_output=True, text=True,
                         env=dict(os.environ, JAX_PLATFORMS="cpu"), check=True).stdout
    assert json.loads(out) == []


def test_got10k_adapter_without_the_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "got10k", None)  # import got10k raises ImportError
    monkeypatch.setitem(sys.modules, "got10k.experiments", None)
    monkeypatch.delitem(sys.modules, "jaxsal.toolkits.got10k", raising=False)
    with pytest.raises(ImportError, match=r"pip install 'jaxsal\[got10k\]'"):
        import jaxsal.toolkits.got10k  # noqa: F401
