"""Loaders on small generated folders with every quirk of the real benchmarks."""

import os
import re

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxsal import datasets as ds
from jaxsal import frames as fr
from jaxsal.datasets import DataError

H, W = 6, 8


def _frame(i: int) -> np.ndarray:
    """A distinct RGB frame: constant colour per frame, pure colours in corners."""
    rgb = np.full((H, W, 3), (10 * i) % 250, np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (0, 0, 255)
    return rgb


def _write_frames(folder, n, ext=".png", digits=4):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(1, n + 1):
        p = folder / f"{i:0{digits}d}{ext}"
        assert cv2.imwrite(str(p), cv2.cvtColor(_frame(i), cv2.COLOR_RGB2BGR))
        paths.append(p)
    return paths


def _gt_text(rows, delim=",", eol="\n", final_eol=True):
    body = eol.join(delim.join(f"{v:g}" for v in r) for r in rows)
    return body + (eol if final_eol else "")


def _make_seq(root, name, n_frames, n_gt, *, delim=",", eol="\n", gt_name="groundtruth_rect.txt"):
    seq = root / name
    _write_frames(seq / "img", n_frames)
    rows = [[i, i + 1, 4, 3] for i in range(1, n_gt + 1)]
    (seq / gt_name).write_bytes(_gt_text(rows, delim, eol).encode())
    return seq, np.array(rows, float)


# ------------------------------------------------------------------ ground truth
@pytest.mark.parametrize("delim", [",", "\t", " ", ", ", "  "])
@pytest.mark.parametrize("eol", ["\n", "\r\n", "\r"])
@pytest.mark.parametrize("final_eol", [True, False])
def test_groundtruth_delimiters_and_line_ends(tmp_path, delim, eol, final_eol):
    rows = [[51, 47, 25, 62], [47.5, 42, 24, 62.25]]
    p = tmp_path / "gt.txt"
    p.write_bytes(_gt_text(rows, delim, eol, final_eol).encode())
    gt = ds.read_groundtruth(p)
    assert gt.dtype == np.float64 and gt.shape == (2, 4)
    np.testing.assert_array_equal(gt, rows)


def test_groundtruth_bom_and_trailing_blank_lines(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_bytes(b"\xef\xbb\xbf1,2,3,4\r\n5,6,7,8\r\n\r\n\n")
    np.testing.assert_array_equal(ds.read_groundtruth(p), [[1, 2, 3, 4], [5, 6, 7, 8]])


def test_vot_polygon_becomes_axis_aligned_box(tmp_path):
    p = tmp_path / "groundtruth.txt"
    # a rotated rectangle and an axis-aligned one given as polygons
    p.write_text("291.827,203.603,396.382,264.289,442.173,185.397,337.618,124.711\n"
                 "132,256,307,256,307,107,132,107\n")
    gt = ds.read_groundtruth(p)
    np.testing.assert_allclose(gt[0], [291.827, 124.711, 442.173 - 291.827, 264.289 - 124.711])
    np.testing.assert_allclose(gt[1], [132, 107, 175, 149])


def test_nan_rows_are_kept(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("1,2,3,4\nNaN,NaN,NaN,NaN\nnan,2,3,4\n")
    gt = ds.read_groundtruth(p)
    assert np.isnan(gt[1]).all() and np.isnan(gt[2, 0]) and gt[2, 1] == 2


@pytest.mark.parametrize("text, pattern", [
    ("1,2,3,4\n1,2,3\n", r"gt.txt:2: 3 values, expected 4"),
    ("1,2,3\n", r"gt.txt:1: 3 values, expected 4 or 8"),
    ("1,2,3,4,5,6,7,8\n1,2,3,4\n", r"gt.txt:2: 4 values, expected 8"),
    ("1,2,3,4\n1,2,x3,4\n", r"gt.txt:2:3: not a number: 'x3'"),
    ("1,2,3,4\n1,,3,4\n", r"gt.txt:2:2: empty field"),
    ("1,2,3,inf\n", r"gt.txt:1:4: not a number"),
    ("1,2,3,1_0\n", r"gt.txt:1:4: not a number"),
    ("1,2,3,4\n\n1,2,3,4\n", r"gt.txt:2: empty line"),
    ("", r"gt.txt: empty file"),
])
def test_groundtruth_errors_name_file_and_line(tmp_path, text, pattern):
    p = tmp_path / "gt.txt"
    p.write_text(text)
    with pytest.raises(DataError, match=pattern):
        ds.read_groundtruth(p)


def test_groundtruth_missing_and_binary(tmp_path):
    with pytest.raises(DataError, match="nope.txt: file not found"):
        ds.read_groundtruth(tmp_path / "nope.txt")
    p = tmp_path / "bin.txt"
    p.write_bytes(b"1,2,3,4\n\xff\xfe\n")
    with pytest.raises(DataError, match="bin.txt:2: not UTF-8"):
        ds.read_groundtruth(p)


finite = st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: float(f"{v:.6g}"))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.lists(st.one_of(finite, st.just(float("nan"))), min_size=4, max_size=4),
                     min_size=1, max_size=10),
       delim=st.sampled_from([",", "\t", " ", " , ", "\t\t"]),
       eol=st.sampled_from(["\n", "\r\n", "\r"]), final_eol=st.booleans())
def test_groundtruth_round_trip_property(tmp_path, rows, delim, eol, final_eol):
    p = tmp_path / "gt.txt"
    p.write_bytes(_gt_text(rows, delim, eol, final_eol).encode())
    np.testing.assert_array_equal(ds.read_groundtruth(p), np.array(rows))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(alphabet="0123456789.,-+eE \t\r\nnaNx", max_size=60))
def test_groundtruth_fuzz_only_raises_data_error(tmp_path, text):
    p = tmp_path / "gt.txt"
    p.write_text(text, newline="")
    try:
        gt = ds.read_groundtruth(p)
    except DataError as e:
        assert str(e).startswith(str(p)) and "\n" not in str(e)
    else:
        assert gt.ndim == 2 and gt.shape[1] == 4 and len(gt) >= 1


# ------------------------------------------------------------------ sequences
def test_load_sequence_truncates_to_groundtruth(tmp_path):
    seq_dir, rows = _make_seq(tmp_path, "Diving", n_frames=7, n_gt=5, delim="\t", eol="\r\n")
    s = ds.load_sequence(seq_dir)
    assert s.name == "Diving" and s.num_frames == 5 and s.video_path is None
    assert [p.name for p in s.frame_paths] == [f"{i:04d}.png" for i in range(1, 6)]
    np.testing.assert_array_equal(s.groundtruth, rows)
    np.testing.assert_array_equal(s.init_box, rows[0])
    assert not s.groundtruth.flags.writeable


def test_load_sequence_start_frame(tmp_path):
    seq_dir, rows = _make_seq(tmp_path, "David", n_frames=8, n_gt=4)
    s = ds.load_sequence(seq_dir, start_frame=3)
    assert [p.name for p in s.frame_paths] == ["0003.png", "0004.png", "0005.png", "0006.png"]
    with pytest.raises(DataError, match=r"David: start_frame 9 outside frames 1..8"):
        ds.load_sequence(seq_dir, start_frame=9)


def test_load_sequence_frames_in_folder_natural_order_and_vot(tmp_path):
    seq = tmp_path / "bag"
    _write_frames(seq, 12, ext=".jpg", digits=1)     # 1.jpg .. 12.jpg, no img/
    (seq / "groundtruth.txt").write_text("1,1,5,1,5,4,1,4\n" * 12)
    s = ds.load_sequence(seq)
    assert [p.name for p in s.frame_paths][:3] == ["1.jpg", "2.jpg", "3.jpg"]
    assert s.frame_paths[-1].name == "12.jpg"
    np.testing.assert_array_equal(s.groundtruth[0], [1, 1, 4, 3])


def test_multiple_targets_and_attributes(tmp_path):
    seq, rows1 = _make_seq(tmp_path, "Jogging", 4, 4, gt_name="groundtruth_rect.1.txt", delim="\t")
    (seq / "groundtruth_rect.2.txt").write_text("9\t9\t2\t2\n" * 4)
    _make_seq(tmp_path, "Girl", 3, 3)
    (tmp_path / "notes").mkdir()                       # not a sequence: skipped
    (tmp_path / "attributes.tsv").write_text(
        "sequence\tIV\tOCC\nGirl\t0\t1\nJogging-1\t1\t1\nJogging-2\t0\t0\n")
    seqs = ds.list_sequences(tmp_path)
    assert [s.name for s in seqs] == ["Girl", "Jogging-1", "Jogging-2"]
    assert [s.attributes for s in seqs] == [("OCC",), ("IV", "OCC"), ()]
    np.testing.assert_array_equal(seqs[1].groundtruth, rows1)
    np.testing.assert_array_equal(seqs[2].groundtruth[0], [9, 9, 2, 2])
    # a single target by number or by name; bare folder is ambiguous
    assert ds.load_sequence(seq, 2).name == "Jogging-2"
    s2 = ds.load_sequence(tmp_path / "Jogging-2")
    assert s2.name == "Jogging-2" and s2.attributes == ()
    with pytest.raises(DataError, match=r"Jogging: 2 targets"):
        ds.load_sequence(seq)
    with pytest.raises(DataError, match=r"groundtruth_rect.3.txt: file not found"):
        ds.load_sequence(seq, 3)


def test_multi_target_folder_with_plain_copy(tmp_path):
    seq, _ = _make_seq(tmp_path, "Jogging", 3, 3, gt_name="groundtruth_rect.1.txt")
    (seq / "groundtruth_rect.2.txt").write_text("5,5,2,2\n" * 3)
    (seq / "groundtruth_rect.txt").write_text((seq / "groundtruth_rect.1.txt").read_text())
    assert [s.name for s in ds.list_sequences(tmp_path)] == ["Jogging-1", "Jogging-2"]
    assert ds.load_sequence(seq).name == "Jogging"


def test_sequence_errors(tmp_path):
    with pytest.raises(DataError, match="missing: sequence folder not found"):
        ds.load_sequence(tmp_path / "missing")
    with pytest.raises(DataError, match="dataset folder not found"):
        ds.list_sequences(tmp_path / "missing")
    empty = tmp_path / "Empty"
    (empty / "img").mkdir(parents=True)
    (empty / "groundtruth_rect.txt").write_text("1,1,2,2\n")
    with pytest.raises(DataError, match=r"Empty/img: no image frames"):
        ds.load_sequence(empty)
    nogt = tmp_path / "d2" / "NoGT"
    _write_frames(nogt / "img", 2)
    with pytest.raises(DataError, match=r"NoGT: no ground truth"):
        ds.list_sequences(tmp_path / "d2")
    (tmp_path / "d3").mkdir()
    with pytest.raises(DataError, match=r"d3: no sequences"):
        ds.list_sequences(tmp_path / "d3")
    bad, _ = _make_seq(tmp_path / "d4", "Bad", 2, 2)
    (bad / "groundtruth_rect.txt").write_text("1,2,3,4\n1,2,3\n")
    with pytest.raises(DataError, match=r"Bad/groundtruth_rect.txt:2: 3 values"):
        ds.list_sequences(tmp_path / "d4")


@pytest.mark.parametrize("first", ["nan,nan,nan,nan", "1,1,0,5", "1,1,5,-2"])
def test_first_box_must_initialise(tmp_path, first):
    seq, _ = _make_seq(tmp_path, "S", 2, 2)
    (seq / "groundtruth_rect.txt").write_text(first + "\n1,1,2,2\n")
    with pytest.raises(DataError, match=r"S/groundtruth_rect.txt:1: the first box must be finite"):
        ds.load_sequence(seq)


def test_nan_rows_after_the_first_are_invalid_frames_not_errors(tmp_path):
    seq, _ = _make_seq(tmp_path, "S", 3, 3)
    (seq / "groundtruth_rect.txt").write_text("1,1,2,2\nNaN,NaN,NaN,NaN\n1,1,2,2\n")
    s = ds.load_sequence(seq)
    assert s.num_frames == 3 and np.isnan(s.groundtruth[1]).all()


def test_read_attributes_errors(tmp_path):
    p = tmp_path / "attributes.tsv"
    p.write_text("sequence\tIV\nA\t2\n")
    with pytest.raises(DataError, match=r"attributes.tsv:2:2: attribute flag must be 0 or 1"):
        ds.read_attributes(p)
    p.write_text("sequence\tIV\tOCC\nA\t1\n")
    with pytest.raises(DataError, match=r"attributes.tsv:2: 2 columns, header has 3"):
        ds.read_attributes(p)


# ------------------------------------------------------------------ frames and cache
def _cache_files(root):
    return sorted(q for q in root.rglob("*") if q.is_file()) if root.exists() else []


def test_load_frames_rgb_and_cache(tmp_path, monkeypatch):
    seq_dir, _ = _make_seq(tmp_path / "data", "S", 5, 4)
    s = ds.load_sequence(seq_dir)
    cache = tmp_path / "cache"
    f = ds.load_frames(s, cache_dir=cache, cache=True)
    assert f.shape == (4, H, W, 3) and f.dtype == np.uint8 and not f.flags.writeable
    for i in range(4):
        np.testing.assert_array_equal(f[i], _frame(i + 1))      # RGB, not BGR
    assert tuple(f[0, 0, 0]) == (255, 0, 0)
    files = _cache_files(cache)
    assert len(files) == 1 and files[0].suffix == ".npy" and files[0].name.startswith("S-")
    assert files[0].parent == cache / "frames"

    def boom(path):
        raise AssertionError(f"decoded {path} again")

    monkeypatch.setattr(fr, "decode_image", boom)
    np.testing.assert_array_equal(ds.load_frames(s, cache_dir=cache, cache=True), f)
    monkeypatch.undo()
    # editing a frame (mtime/size) invalidates the entry
    p = s.frame_paths[2]
    cv2.imwrite(str(p), np.zeros((H, W, 3), np.uint8))
    os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns + 10**9))
    g = ds.load_frames(s, cache_dir=cache, cache=True)
    assert g[2].max() == 0 and len(list(cache.glob("frames/*.npy"))) == 2
    assert not [q for q in _cache_files(cache) if q.name.endswith(".tmp")]


def test_cache_env_var_and_no_cache(tmp_path, monkeypatch):
    seq_dir, _ = _make_seq(tmp_path, "S", 2, 2)
    s = ds.load_sequence(seq_dir)
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "envcache"))
    assert ds.cache_root() == tmp_path / "envcache"
    f = ds.load_frames(s)                                           # the default writes nothing
    assert f.shape == (2, H, W, 3) and not (tmp_path / "envcache").exists()
    ds.load_frames(s, cache=True)
    assert len(list((tmp_path / "envcache").glob("frames/*.npy"))) == 1
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "other"))
    f = ds.load_frames(s, cache=False)
    assert f.shape == (2, H, W, 3) and not (tmp_path / "other").exists()
    chunks = list(ds.iter_frame_chunks(s, 1, cache=False))
    assert [c[0] for c in chunks] == [0, 1] and chunks[1][1].shape == (1, H, W, 3)
    assert [c[0] for c in ds.iter_frame_chunks(s, 1)] == [0, 1] and not (tmp_path / "other").exists()


def test_grayscale_and_rgba_frames(tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "1.png"), np.full((H, W), 77, np.uint8))
    bgra = np.zeros((H, W, 4), np.uint8)
    bgra[..., 0], bgra[..., 2], bgra[..., 3] = 200, 10, 0          # B=200, R=10, alpha 0
    cv2.imwrite(str(folder / "2.png"), bgra)
    s = ds.image_folder(folder, "1,1,3,3")
    assert s.groundtruth is None and s.num_frames == 2
    np.testing.assert_array_equal(s.init_box, [1, 1, 3, 3])
    f = ds.load_frames(s, cache=False)
    assert (f[0] == 77).all()
    np.testing.assert_array_equal(ds.decode_image(str(folder / "2.png")), f[1])
    assert tuple(f[1, 0, 0]) == (10, 0, 200)                        # RGB, alpha dropped


@pytest.mark.parametrize("damage, pattern", [
    ("mixed", r"0003.png: frame is 9x6, 0001.png is 8x6 \(mixed frame sizes\)"),
    ("garbage", r"0002.png: cannot decode image"),
    ("empty", r"0002.png: empty image file"),
    ("truncated_png", r"0002.png: cannot decode image"),
])
def test_bad_frames_name_the_file(tmp_path, damage, pattern):
    seq_dir, _ = _make_seq(tmp_path, "S", 3, 3)
    img = seq_dir / "img"
    if damage == "mixed":
        cv2.imwrite(str(img / "0003.png"), np.zeros((H, W + 1, 3), np.uint8))
    elif damage == "garbage":
        (img / "0002.png").write_bytes(b"not an image at all")
    elif damage == "empty":
        (img / "0002.png").write_bytes(b"")
    else:
        data = (img / "0002.png").read_bytes()
        (img / "0002.png").write_bytes(data[: len(data) // 2])
    s = ds.load_sequence(seq_dir)
    with pytest.raises(DataError, match=pattern):
        ds.load_frames(s, cache_dir=tmp_path / "cache", cache=True)
    assert not _cache_files(tmp_path / "cache")             # nothing half-written
    with pytest.raises(DataError, match=pattern):
        ds.load_frames(s)


def test_truncated_jpeg(tmp_path):
    folder = tmp_path / "j"
    _write_frames(folder, 2, ext=".jpg")
    data = (folder / "0002.jpg").read_bytes()
    (folder / "0002.jpg").write_bytes(data[:-2])           # drop the EOI marker
    with pytest.raises(DataError, match=r"0002.jpg: truncated JPEG"):
        ds.load_frames(ds.image_folder(folder, [1, 1, 2, 2]), cache=False)
    (folder / "0002.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"0002.jpg: truncated JPEG"):
        ds.load_frames(ds.image_folder(folder, [1, 1, 2, 2]), cache=False)
    (folder / "0002.jpg").write_bytes(data + b"\0" * 500 + b"trailing metadata")   # still valid
    f = ds.load_frames(ds.image_folder(folder, [1, 1, 2, 2]), cache=False)
    assert f.shape == (2, H, W, 3)


def test_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    assert w.isOpened()
    for i in range(6):
        rgb = np.zeros((24, 32, 3), np.uint8)
        rgb[..., 0] = 40 * i                               # red ramps up
        w.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    w.release()
    s = ds.video_file(path, "2,3,10,8")
    assert s.num_frames == 6 and s.frame_paths is None and s.name == "clip"
    f = ds.load_frames(s, cache_dir=tmp_path / "cache", cache=True)
    assert f.shape == (6, 24, 32, 3)
    np.testing.assert_allclose(f[..., 0].mean(axis=(1, 2)), 40 * np.arange(6), atol=4)  # lossy MJPG
    assert f[..., 2].mean() < 4
    np.testing.assert_array_equal(ds.load_frames(s, cache_dir=tmp_path / "cache", cache=True), f)
    np.testing.assert_array_equal(ds.load_frames(s), f)
    assert ds.video_file(path, "2,3,10,8", count_frames=False).num_frames == 6   # the container's count
    with pytest.raises(DataError, match="video file not found"):
        ds.video_file(tmp_path / "none.avi", "1,1,2,2")
    (tmp_path / "bad.avi").write_bytes(b"garbage")
    with pytest.raises(DataError, match="bad.avi: cannot open as a video|bad.avi: video has no"):
        ds.video_file(tmp_path / "bad.avi", "1,1,2,2")


@pytest.mark.parametrize("box", ["1,2,3", "1,2,0,4", "a,b,c,d", [1, 2, np.nan, 4], "1,2,3,-4"])
def test_parse_box_errors(box):
    with pytest.raises(ValueError, match="initial box"):
        ds.parse_box(box)


def test_parse_box_forms():
    np.testing.assert_array_equal(ds.parse_box("10, 20,30 40"), [10, 20, 30, 40])
    np.testing.assert_array_equal(ds.parse_box((1, 2, 3.5, 4)), [1, 2, 3.5, 4])


def test_error_messages_are_one_line(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("1,2,3,4\n1,2,3,zz\n")
    with pytest.raises(DataError) as e:
        ds.read_groundtruth(p)
    assert "\n" not in str(e.value) and re.match(rf"^{re.escape(str(p))}:2:4: ", str(e.value))
    assert isinstance(e.value, ValueError)


def test_open_input_dispatch(tmp_path):
    seq, rows = _make_seq(tmp_path, "Jogging", 3, 3, gt_name="groundtruth_rect.1.txt")
    (seq / "groundtruth_rect.2.txt").write_text("5,5,2,2\n" * 3)
    s = ds.open_input(tmp_path / "Jogging-2")
    assert s.name == "Jogging-2" and s.groundtruth is not None
    s = ds.open_input(seq, "2,2,3,3", target=1)
    np.testing.assert_array_equal(s.init_box, [2, 2, 3, 3])
    np.testing.assert_array_equal(s.groundtruth, rows)            # GT kept for scoring
    plain = tmp_path / "plain"
    _write_frames(plain, 2)
    assert ds.open_input(plain, "1,1,2,2").groundtruth is None
    with pytest.raises(DataError, match=r"plain: no ground truth here, so an initial box"):
        ds.open_input(plain)
    with pytest.raises(DataError, match=r"nothing: no such file or folder"):
        ds.open_input(tmp_path / "nothing", "1,1,2,2")
    with pytest.raises(DataError, match=r"Nope-3: sequence folder not found"):
        ds.open_input(tmp_path / "Nope-3")
    vid = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), 5, (16, 8))
    for _ in range(3):
        w.write(np.zeros((8, 16, 3), np.uint8))
    w.release()
    assert ds.open_input(vid, "1,1,2,2").num_frames == 3
