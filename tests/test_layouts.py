"""Benchmark folders as they ship: a tiny generated copy of each layout, loaded as a new user would.

OTB (test_datasets.py), VOT 2015 (test_datasets.py), VOT 2016+ (``color/``,
polygons, ``sequence``, ``*.tag``; VOT 2020 masks refused), GOT-10k
(``list.txt``, labels, the test split), LaSOT (two levels, occlusion files)
and UAV123 as distributed (``data_seq`` + ``anno``, split sequences).
"""

import cv2
import numpy as np
import pytest

from jaxsal import datasets as ds
from jaxsal.cli import main
from jaxsal.datasets import DataError

H, W = 12, 16


def _frames(folder, n, *, digits=8, ext=".jpg", start=1):
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(start, start + n):
        img = np.full((H, W, 3), (20 * i) % 250, np.uint8)
        img[2:6, 3:8] = (0, 0, 255)
        assert cv2.imwrite(str(folder / f"{i:0{digits}d}{ext}"), img)


def _boxes(n, x0=3.0):
    return np.array([[x0 + i, 3.0, 5.0, 4.0] for i in range(n)])


def _write_rows(path, rows, delim=","):
    path.write_text("".join(delim.join(f"{v:g}" for v in r) + "\n" for r in rows))


# ------------------------------------------------------------------ VOT 2016+
def _vot2016(root, name, n=5):
    seq = root / name
    _frames(seq / "color", n)
    b = _boxes(n)
    poly = np.stack([b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3],
                     b[:, 0], b[:, 1] + b[:, 3]], axis=1)
    _write_rows(seq / "groundtruth.txt", poly)
    (seq / "sequence").write_text("channels.color=color/%08d.jpg\nfps=30\nformat=default\nname=" + name + "\n")
    (seq / "occlusion.tag").write_text("0\n0\n1\n")  # VOT leaves trailing zeros out
    (seq / "camera_motion.tag").write_text("")
    return seq, b


def test_vot2016_sequence_and_root(tmp_path):
    seq, b = _vot2016(tmp_path, "ball1")
    s = ds.load_sequence(seq)
    assert s.num_frames == 5 and s.frame_paths[0].parent.name == "color"
    np.testing.assert_allclose(s.groundtruth, b)
    np.testing.assert_array_equal(s.flags["occlusion"], [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(s.flags["camera_motion"], np.zeros(5))
    _vot2016(tmp_path, "ants1", n=3)
    (tmp_path / "list.txt").write_text("ball1\nants1\n")
    assert [x.name for x in ds.list_sequences(tmp_path)] == ["ball1", "ants1"]  # list.txt order
    assert ds.open_input(seq).num_frames == 5


def test_vot_frames_where_the_sequence_file_points(tmp_path):
    seq, _ = _vot2016(tmp_path, "s")
    (seq / "color").rename(seq / "rgb")
    (seq / "sequence").write_text("channels.color=rgb/%08d.jpg\n")
    assert ds.load_sequence(seq).frame_paths[0].parent.name == "rgb"


def test_vot2020_masks_are_refused_with_one_line(tmp_path):
    seq, _ = _vot2016(tmp_path, "m")
    (seq / "groundtruth.txt").write_text("m3,3,5,4,0,20\nm4,3,5,4,0,20\n")
    with pytest.raises(DataError, match=r"groundtruth.txt:1: a VOT segmentation mask"):
        ds.load_sequence(seq)


def test_vot_list_naming_a_missing_folder(tmp_path):
    _vot2016(tmp_path, "a", n=3)
    (tmp_path / "list.txt").write_text("a\nb\n")
    with pytest.raises(DataError, match=r"list.txt:2: sequence folder .*b not found"):
        ds.list_sequences(tmp_path)


# ------------------------------------------------------------------ GOT-10k
def _got10k(root, name, n=6, *, cover=None, absence=None, gt_rows=None):
    seq = root / name
    _frames(seq, n)
    b = _boxes(n)
    _write_rows(seq / "groundtruth.txt", b[: gt_rows or n])
    if cover is not None:
        (seq / "cover.label").write_text("".join(f"{c}\n" for c in cover))
    if absence is not None:
        (seq / "absence.label").write_text("".join(f"{a}\n" for a in absence))
        (seq / "cut_by_image.label").write_text("0\n" * n)
    (seq / "meta_info.ini").write_text("[METAINFO]\nresolution: (16, 12)\n")
    return seq, b


def test_got10k_absent_frames_are_nan_rows(tmp_path):
    val = tmp_path / "val"
    seq, b = _got10k(val, "GOT-10k_Val_000002", cover=[8, 8, 0, 3, 0, 8], absence=[0, 0, 1, 0, 0, 0])
    _got10k(val, "GOT-10k_Val_000001", n=4, absence=[0, 1, 0, 0])  # no cover.label: absence decides
    (val / "list.txt").write_text("GOT-10k_Val_000002\nGOT-10k_Val_000001\n")
    seqs = ds.list_sequences(val)
    assert [s.name for s in seqs] == ["GOT-10k_Val_000002", "GOT-10k_Val_000001"]
    s = seqs[0]
    # the got10k toolkit scores ious[cover > 0]: frames 3 and 5 (cover 0) are not the target's
    assert np.isnan(s.groundtruth[[2, 4]]).all() and np.isfinite(s.groundtruth[[0, 1, 3, 5]]).all()
    np.testing.assert_array_equal(s.flags["cover"], [8, 8, 0, 3, 0, 8])
    np.testing.assert_array_equal(s.flags["absence"], [0, 0, 1, 0, 0, 0])
    assert np.isnan(seqs[1].groundtruth[1]).all() and np.isfinite(seqs[1].groundtruth[[0, 2, 3]]).all()
    assert not s.groundtruth.flags.writeable
    # a GOT-10k root with train / val / test folders: one level down, each folder's list.txt
    assert [x.name for x in ds.list_sequences(tmp_path)] == ["GOT-10k_Val_000002", "GOT-10k_Val_000001"]


def test_got10k_test_split_has_the_first_box_only(tmp_path):
    seq, b = _got10k(tmp_path / "test", "GOT-10k_Test_000001", n=5, gt_rows=1)
    s = ds.load_sequence(seq)
    assert s.groundtruth is None and s.num_frames == 5 and len(s.frame_paths) == 5
    np.testing.assert_array_equal(s.init_box, b[0])


def test_got10k_short_label_file(tmp_path):
    seq, _ = _got10k(tmp_path, "S", n=4, cover=[8, 8])
    with pytest.raises(DataError, match=r"cover.label: 2 flags for 4 frames"):
        ds.load_sequence(seq)
    (seq / "cover.label").write_text("8\nx\n8\n8\n")
    with pytest.raises(DataError, match=r"cover.label:2: expected an integer flag"):
        ds.load_sequence(seq)


# ------------------------------------------------------------------ LaSOT
def _lasot(root, cls, k, n=5, occ=(0,) * 5, oov=(0,) * 5):
    seq = root / cls / f"{cls}-{k}"
    _frames(seq / "img", n)
    b = _boxes(n)
    _write_rows(seq / "groundtruth.txt", b)
    (seq / "full_occlusion.txt").write_text(",".join(map(str, occ)))
    (seq / "out_of_view.txt").write_text(",".join(map(str, oov)) + "\n")
    (seq / "nlp.txt").write_text(f"a {cls}\n")
    return seq, b


def test_lasot_two_levels_and_absent_frames(tmp_path):
    _lasot(tmp_path, "airplane", 1, occ=(0, 1, 0, 0, 0), oov=(0, 0, 0, 1, 0))
    _lasot(tmp_path, "airplane", 10)
    _lasot(tmp_path, "bear", 2, n=3, occ=(0, 0, 0), oov=(0, 0, 0))
    seqs = ds.list_sequences(tmp_path)
    assert [s.name for s in seqs] == ["airplane-1", "airplane-10", "bear-2"]
    s = seqs[0]
    np.testing.assert_array_equal(s.flags["full_occlusion"], [0, 1, 0, 0, 0])
    np.testing.assert_array_equal(s.flags["out_of_view"], [0, 0, 0, 1, 0])
    # LaSOT's calc_seq_err_robust.m drops absent frames from the counts, not from the denominator:
    # under OTB's rule a NaN row is the same failure in the success curve
    assert np.isnan(s.groundtruth[[1, 3]]).all() and np.isfinite(s.groundtruth[[0, 2, 4]]).all()
    assert np.isfinite(seqs[1].groundtruth).all()


def test_lasot_success_curve_matches_its_toolkit(tmp_path):
    """The AUC of a LaSOT sequence under jaxsal.metrics equals calc_seq_err_robust.m's:
    absent frames removed from the counts, the denominator the full length."""
    from jaxsal import metrics

    seq, b = _lasot(tmp_path, "cat", 1, occ=(0, 1, 0, 0, 0), oov=(0, 0, 0, 1, 0))
    s = ds.load_sequence(seq)
    pred = b + np.array([[0, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0]])
    keep = np.array([True, False, True, False, True])
    ov = metrics.iou(pred[keep], b[keep])
    ov[0] = 1.0  # frame 1 is the ground truth
    lasot = np.array([(ov > t).sum() / (5 + np.finfo(float).eps) for t in metrics.SUCCESS_THRESHOLDS])
    np.testing.assert_allclose(metrics.success_curve(pred, s.groundtruth), lasot)


# ------------------------------------------------------------------ UAV123 as distributed
def _uav(root):
    _frames(root / "data_seq" / "UAV123" / "bike1", 4, digits=6)
    _frames(root / "data_seq" / "UAV123" / "bird1", 12, digits=6)
    anno = root / "anno" / "UAV123"
    anno.mkdir(parents=True)
    b = _boxes(4)
    b[2] = np.nan  # out of view
    _write_rows(anno / "bike1.txt", b)
    return b


def test_uav123_as_distributed(tmp_path, monkeypatch):
    _uav(tmp_path)
    # bird1_2 covers frames 775..1477 of bird1 in the real set; a tiny stand-in range here
    splits = dict(ds.UAV123_SPLITS, bird1_2=("bird1", 5, 9))
    monkeypatch.setattr(ds, "UAV123_SPLITS", splits)
    _write_rows(tmp_path / "anno" / "UAV123" / "bird1_2.txt", _boxes(5))
    seqs = ds.list_sequences(tmp_path)
    assert [s.name for s in seqs] == ["bike1", "bird1_2"]
    assert np.isnan(seqs[0].groundtruth[2]).all()
    np.testing.assert_array_equal(seqs[0].flags["out_of_view"], [0, 0, 1, 0])
    assert [p.name for p in seqs[1].frame_paths] == [f"{i:06d}.jpg" for i in range(5, 10)]
    # one sequence by its annotation file, and an annotation set by its folder
    s = ds.open_input(tmp_path / "anno" / "UAV123" / "bird1_2.txt")
    assert s.name == "bird1_2" and s.num_frames == 5
    assert [x.name for x in ds.list_sequences(tmp_path / "anno" / "UAV123")] == ["bike1", "bird1_2"]


def test_uav123_real_split_table_and_unknown_split(tmp_path):
    assert ds.UAV123_SPLITS["bird1_2"] == ("bird1", 775, 1477)
    assert ds.UAV123_SPLITS["uav1_3"] == ("uav1", 2473, 3469)
    _uav(tmp_path)
    _write_rows(tmp_path / "anno" / "UAV123" / "bike1_7.txt", _boxes(2))
    with pytest.raises(DataError, match=r"bike1_7.txt: no frames folder .* \(a part of .*bike1 whose frame range"):
        ds.list_sequences(tmp_path)


# ------------------------------------------------------------------ the command line on each layout
def test_eval_on_every_layout(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "cache"))
    _lasot(tmp_path / "lasot", "cat", 1, occ=(0, 0, 1, 0, 0))
    _got10k(tmp_path / "got", "GOT-10k_Val_000001", n=5, cover=[8, 8, 0, 8, 8])
    (tmp_path / "got" / "list.txt").write_text("GOT-10k_Val_000001\n")
    _vot2016(tmp_path / "vot", "ball1")
    _uav(tmp_path / "uav")
    for name in ("lasot", "got", "vot", "uav"):
        res = tmp_path / f"res-{name}"
        assert main(["eval", str(tmp_path / name), "--mode", "color", "--particles", "16", "--results", str(res)]) == 0
        assert (res / "report.json").is_file()
    out = capsys.readouterr().out
    assert "cat-1" in out and "GOT-10k_Val_000001" in out and "ball1" in out and "bike1" in out
    # the test split (first box only) tracks with `jaxsal track`, and `eval` says why it cannot score it
    _got10k(tmp_path / "test", "GOT-10k_Test_000001", n=4, gt_rows=1)
    assert main(["track", str(tmp_path / "test" / "GOT-10k_Test_000001"), "--mode", "color", "--particles", "16",
                 "--out", str(tmp_path / "t.txt")]) == 0
    assert len((tmp_path / "t.txt").read_text().splitlines()) == 4
    capsys.readouterr()
    assert main(["eval", str(tmp_path / "test"), "--mode", "color", "--particles", "16"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "first frame" in err[0] and "GOT-10k_Test_000001" in err[0]
