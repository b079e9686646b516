"""Frame streams and the bounded cache, on tiny generated folders and videos."""

import dataclasses
import datetime
import gc
import os
import re
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from jaxsal import datasets as ds
from jaxsal import frames as fr
from jaxsal.datasets import DataError

H, W = 6, 8


def _frame(i: int, h=H, w=W) -> np.ndarray:
    """Frame ``i`` (1-based): a constant level plus pure red / blue corner pixels (RGB)."""
    rgb = np.full((h, w, 3), (10 * i) % 250, np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (0, 0, 255)
    return rgb


def _folder(path, n, ext=".png"):
    path.mkdir(parents=True, exist_ok=True)
    for i in range(1, n + 1):
        assert cv2.imwrite(str(path / f"{i:04d}{ext}"), cv2.cvtColor(_frame(i), cv2.COLOR_RGB2BGR))
    return ds.image_folder(path, "1,1,3,3")


def _video(path, n, size=(32, 24)):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, size)
    assert w.isOpened()
    for i in range(n):
        rgb = np.zeros((size[1], size[0], 3), np.uint8)
        rgb[..., 0] = 30 * i                                   # red ramps up
        w.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    w.release()
    return ds.video_file(path, "1,1,4,4")


def _threads():
    return [t.name for t in threading.enumerate() if t.name.startswith(("jaxsal-frames", "jaxsal-decode"))]


def _files(root):
    return sorted(q for q in root.rglob("*") if q.is_file()) if root.exists() else []


@pytest.fixture(autouse=True)
def _no_leaks(monkeypatch, tmp_path):
    monkeypatch.delenv("JAXSAL_CACHE_MAX", raising=False)
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "default-cache"))
    yield
    gc.collect()
    assert not _threads(), "a stream left its thread running"


# ------------------------------------------------------------------ chunking
@pytest.mark.parametrize("prefetch", [0, 1, 2])
def test_chunks_sizes_order_and_rgb(tmp_path, prefetch):
    seq = _folder(tmp_path / "f", 7)
    chunks = list(fr.iter_chunks(seq, 3, prefetch=prefetch))
    assert [len(c) for c in chunks] == [3, 3, 1]
    got = np.concatenate(chunks)
    assert got.dtype == np.uint8 and got.shape == (7, H, W, 3)
    for i in range(7):
        np.testing.assert_array_equal(got[i], _frame(i + 1))
    assert tuple(got[0, 0, 0]) == (255, 0, 0) and tuple(got[0, 0, 1]) == (0, 0, 255)   # RGB, not BGR
    assert [len(c) for c in fr.iter_chunks(seq, 3, start=2, prefetch=prefetch)] == [3, 2]
    np.testing.assert_array_equal(next(fr.iter_chunks(seq, 3, start=2))[0], _frame(3))
    assert list(fr.iter_chunks(seq, 3, start=7)) == []
    assert [len(c) for c in fr.iter_chunks(seq, 100)] == [7]
    assert not (tmp_path / "default-cache").exists()           # nothing on disk by default


def test_argument_errors(tmp_path):
    seq = _folder(tmp_path / "f", 2)
    for kw, msg in [(dict(chunk=0), "chunk must be positive"), (dict(chunk=2, prefetch=-1), "prefetch"),
                    (dict(chunk=2, start=3), r"start must be in 0..2")]:
        with pytest.raises(ValueError, match=msg):
            fr.iter_chunks(seq, **kw)                            # eager, before any thread starts
    with pytest.raises(DataError, match="E: sequence has no frames"):
        fr.iter_chunks(dataclasses.replace(seq, name="E", num_frames=0), 2)


def test_benchmark_sequence_and_grayscale(tmp_path):
    d = tmp_path / "Seq"
    _folder(d / "img", 5)
    cv2.imwrite(str(d / "img" / "0002.png"), np.full((H, W), 77, np.uint8))   # grayscale frame
    (d / "groundtruth_rect.txt").write_text("1,1,3,3\n" * 4)
    seq = ds.load_sequence(d)
    got = np.concatenate(list(fr.iter_chunks(seq, 2)))
    assert got.shape == (4, H, W, 3) and (got[1] == 77).all()
    np.testing.assert_array_equal(got, ds.load_frames(seq))


def test_video_chunks_and_start(tmp_path):
    seq = _video(tmp_path / "clip.avi", 7)
    chunks = list(fr.iter_chunks(seq, 3))
    assert [c.shape for c in chunks] == [(3, 24, 32, 3), (3, 24, 32, 3), (1, 24, 32, 3)]
    got = np.concatenate(chunks)
    np.testing.assert_allclose(got[..., 0].mean(axis=(1, 2)), 30 * np.arange(7), atol=4)   # lossy MJPG
    assert got[..., 2].mean() < 4                                                          # RGB order
    late = np.concatenate(list(fr.iter_chunks(seq, 3, start=4)))
    np.testing.assert_array_equal(late, got[4:])


# ------------------------------------------------------------------ threads
def test_early_stop_close_gc_and_consumer_exception(tmp_path):
    seq = _folder(tmp_path / "f", 12)
    g = fr.iter_chunks(seq, 2, prefetch=2)
    assert not _threads()                                        # nothing starts before the first next
    next(g)
    assert "jaxsal-frames" in _threads()
    g.close()
    assert not _threads()
    g = fr.iter_chunks(seq, 2)
    next(g)
    del g
    gc.collect()
    assert not _threads()
    with pytest.raises(RuntimeError, match="consumer"):
        for _ in fr.iter_chunks(seq, 2):
            raise RuntimeError("consumer failed")
    gc.collect()
    assert not _threads()
    fr.iter_chunks(seq, 2)                                       # never started: nothing to clean
    assert not _threads()


def test_producer_error_is_raised_in_the_consumer(tmp_path, monkeypatch):
    seq = _folder(tmp_path / "f", 6)
    real = fr.decode_image

    def flaky(path):
        if path.name == "0005.png":
            raise RuntimeError("decoder bug")
        return real(path)

    monkeypatch.setattr(fr, "decode_image", flaky)
    got = []
    with pytest.raises(RuntimeError, match="decoder bug"):
        for c in fr.iter_chunks(seq, 3):
            got.append(c)
    assert [len(c) for c in got] == [3, 1]


def test_decoding_stays_a_bounded_distance_ahead(tmp_path, monkeypatch):
    seq = _folder(tmp_path / "f", 60)
    decoded, real = [], fr.decode_image

    def counting(path):
        decoded.append(path)
        return real(path)

    monkeypatch.setattr(fr, "decode_image", counting)
    chunk, prefetch, workers = 2, 2, 2
    g = fr.iter_chunks(seq, chunk, prefetch=prefetch, workers=workers)
    next(g)
    time.sleep(0.5)                                              # the consumer stalls
    # the queue, the chunk held by the blocked producer, the consumer's, and the pool's window
    assert len(decoded) <= (prefetch + 2) * chunk + 2 * workers < 60
    g.close()


# ------------------------------------------------------------------ errors mid-stream
def _collect(it):
    got = []
    with pytest.raises(DataError) as e:
        for c in it:
            got.append(c)
    assert "\n" not in str(e.value)
    return [len(c) for c in got], got, str(e.value)


@pytest.mark.parametrize("bad, lengths", [(5, [3, 1]), (4, [3]), (1, [])])
@pytest.mark.parametrize("damage", ["garbage", "truncated_jpeg", "missing"])
def test_good_frames_first_then_the_error_naming_the_frame(tmp_path, bad, lengths, damage):
    seq = _folder(tmp_path / "f", 7, ext=".jpg")
    p = seq.frame_paths[bad - 1]
    if damage == "garbage":
        p.write_bytes(b"not an image")
        pattern = rf"{p.name}: cannot decode image"
    elif damage == "truncated_jpeg":
        p.write_bytes(p.read_bytes()[:-2])
        pattern = rf"{p.name}: truncated JPEG"
    else:
        p.unlink()
        pattern = rf"{p.name}: cannot read"
    n, got, msg = _collect(fr.iter_chunks(seq, 3))
    assert n == lengths and msg.startswith(str(p)) and re.search(pattern, msg)
    if got:
        reference = [cv2.cvtColor(cv2.imread(str(q)), cv2.COLOR_BGR2RGB) for q in seq.frame_paths[:bad - 1]]
        np.testing.assert_array_equal(np.concatenate(got), reference)


def test_size_change_mid_stream(tmp_path):
    seq = _folder(tmp_path / "f", 6)
    cv2.imwrite(str(seq.frame_paths[4]), np.zeros((H, W + 1, 3), np.uint8))
    n, _, msg = _collect(fr.iter_chunks(seq, 4))
    assert n == [4] and msg == f"{seq.frame_paths[4]}: frame is 9x6, 0001.png is 8x6 (mixed frame sizes)"
    n, _, msg = _collect(fr.iter_chunks(seq, 3, start=2))           # compared with the first frame read
    assert n == [2] and msg.endswith("frame is 9x6, 0003.png is 8x6 (mixed frame sizes)")


def test_video_that_ends_early(tmp_path):
    seq = dataclasses.replace(_video(tmp_path / "clip.avi", 5), num_frames=8)
    n, got, msg = _collect(fr.iter_chunks(seq, 3))
    assert n == [3, 2] and msg == f"{tmp_path / 'clip.avi'}: frame 6 of 8 cannot be decoded"
    n, _, msg = _collect(fr.iter_chunks(dataclasses.replace(seq, num_frames=7), 5, cache=tmp_path / "c"))
    assert n == [5] and msg.endswith("frame 6 of 7 cannot be decoded") and not _files(tmp_path / "c")


def test_video_that_will_not_open_mid_life(tmp_path):
    seq = _video(tmp_path / "clip.avi", 3)
    (tmp_path / "clip.avi").write_bytes(b"garbage")
    with pytest.raises(DataError, match="clip.avi: cannot open as a video"):
        list(fr.iter_chunks(seq, 2))


# ------------------------------------------------------------------ as_chunks
def test_as_chunks_array_views():
    x = np.arange(7 * 2 * 3 * 3, dtype=np.uint8).reshape(7, 2, 3, 3)
    chunks = list(fr.as_chunks(x, 3))
    assert [len(c) for c in chunks] == [3, 3, 1] and all(np.shares_memory(c, x) for c in chunks)
    np.testing.assert_array_equal(np.concatenate(chunks), x)
    f = np.full((5, 2, 3, 3), 0.5, np.float32)
    f[3, 1, 1, 1] = 1.5
    got = []
    with pytest.raises(ValueError, match=r"frames: frame 4: values outside \[0, 1\] \(min 0.5, max 1.5\)"):
        for c in fr.as_chunks(f, 2):
            got.append(c)
    assert [len(c) for c in got] == [2, 1]                       # frame 3 came out before the error


def test_as_chunks_frames_and_mixed_chunks():
    frames = [_frame(i) for i in range(1, 12)]
    ref = np.stack(frames)
    out = list(fr.as_chunks(iter(frames), 4))
    assert [len(c) for c in out] == [4, 4, 3]
    np.testing.assert_array_equal(np.concatenate(out), ref)
    items = [ref[0:1], ref[1:6], ref[6], ref[7:7], ref[7:11]]   # lengths 1, 5, frame, 0, 4
    out = list(fr.as_chunks(items, 4))
    assert [len(c) for c in out] == [4, 4, 3]
    np.testing.assert_array_equal(np.concatenate(out), ref)
    aligned = list(fr.as_chunks([ref[:8], ref[8:]], 4))         # whole chunks pass through as views
    assert np.shares_memory(aligned[0], ref) and [len(c) for c in aligned] == [4, 4, 3]
    floats = list(fr.as_chunks((f / 255.0 for f in frames), 5))
    assert floats[0].dtype == np.float64 and [len(c) for c in floats] == [5, 5, 1]


@pytest.mark.parametrize("bad, error, pattern, lengths", [
    (np.zeros((H, W), np.uint8), ValueError, r"frames item 3: expected a frame \(H, W, 3\)", [2, 1]),
    (np.zeros((H, W, 4), np.uint8), ValueError, r"frames item 3: 4 channels, expected 3", [2, 1]),
    (np.zeros((H, W, 3), np.int64), TypeError, r"frames item 3: dtype int64, expected uint8 or float", [2, 1]),
    (np.zeros((H, W, 3), np.float32), TypeError, r"frames item 3: dtype float32, the first item's is uint8", [2, 1]),
    (np.zeros((2, H, W + 1, 3), np.uint8), ValueError,
     r"frames item 3 \(frame 4\): frame is 9x6, frame 1 is 8x6 \(mixed frame sizes\)", [2, 1]),
    ("text", ValueError, r"frames item 3: expected a frame", [2, 1]),
])
def test_as_chunks_bad_items_after_good_ones(bad, error, pattern, lengths):
    items = [_frame(1), _frame(2)[None], _frame(3), bad, _frame(5)]
    got = []
    with pytest.raises(error, match=pattern):
        for c in fr.as_chunks(items, 2):
            got.append(c)
    assert [len(c) for c in got] == lengths
    np.testing.assert_array_equal(np.concatenate(got), np.stack([_frame(1), _frame(2), _frame(3)]))


def test_as_chunks_float_range_inside_an_item_and_iterator_errors():
    good = np.full((3, H, W, 3), 0.25)
    bad = good.copy()
    bad[1, 0, 0, 0] = np.nan
    got = []
    with pytest.raises(ValueError, match=r"frames item 1 \(frame 5\): values outside \[0, 1\]"):
        for c in fr.as_chunks([good, bad], 2):
            got.append(c)
    assert [len(c) for c in got] == [2, 2]                       # frames 1-4, not the NaN one

    def camera():
        yield from (_frame(i) for i in range(1, 4))
        raise OSError("camera unplugged")

    got = []
    with pytest.raises(OSError, match="unplugged"):
        for c in fr.as_chunks(camera(), 2):
            got.append(c)
    assert [len(c) for c in got] == [2, 1]


def test_as_chunks_argument_errors_and_sequence(tmp_path):
    with pytest.raises(ValueError, match=r"frames: expected a \(T, H, W, 3\) array, got shape \(6, 8, 3\)"):
        fr.as_chunks(np.zeros((H, W, 3), np.uint8), 2)
    with pytest.raises(TypeError, match="dtype int32"):
        fr.as_chunks(np.zeros((2, H, W, 3), np.int32), 2)
    with pytest.raises(TypeError, match="got int"):
        fr.as_chunks(5, 2)
    with pytest.raises(ValueError, match="chunk must be positive"):
        fr.as_chunks(np.zeros((2, H, W, 3), np.uint8), 0)
    seq = _folder(tmp_path / "f", 5)
    assert [len(c) for c in fr.as_chunks(seq, 2)] == [2, 2, 1]
    g = fr.as_chunks(fr.iter_chunks(seq, 3), 2)                 # closing the re-chunker closes the stream
    next(g)
    g.close()
    assert not _threads()


# ------------------------------------------------------------------ the cache
def test_cache_hit_reads_instead_of_decoding(tmp_path, monkeypatch):
    seq = _folder(tmp_path / "f", 7)
    root = tmp_path / "c"
    first = list(fr.iter_chunks(seq, 3, cache=root))
    (entry,) = fr.cache_info(root)
    assert entry.name == "f" and entry.frames == 7 and entry.shape == (H, W, 3)
    assert entry.bytes == entry.path.stat().st_size and entry.path.parent == root / "frames"

    def boom(path):
        raise AssertionError(f"decoded {path} again")

    monkeypatch.setattr(fr, "decode_image", boom)
    again = list(fr.iter_chunks(seq, 3, cache=root))
    assert [len(c) for c in again] == [3, 3, 1]
    np.testing.assert_array_equal(np.concatenate(again), np.concatenate(first))
    late = list(fr.iter_chunks(seq, 4, start=2, cache=root, prefetch=0))
    assert [len(c) for c in late] == [4, 1]
    np.testing.assert_array_equal(np.concatenate(late), np.concatenate(first)[2:])
    mm = fr.cached_frames(seq, cache_dir=root)
    assert mm.shape == (7, H, W, 3) and not mm.flags.writeable
    np.testing.assert_array_equal(mm, np.concatenate(first))
    monkeypatch.setenv("JAXSAL_CACHE", str(root))
    np.testing.assert_array_equal(np.concatenate(list(fr.iter_chunks(seq, 3, cache=True))), mm)


def test_cache_hit_for_a_video(tmp_path, monkeypatch):
    seq = _video(tmp_path / "clip.avi", 4)
    first = np.concatenate(list(fr.iter_chunks(seq, 3, cache=tmp_path / "c")))
    monkeypatch.setattr(fr.cv2, "VideoCapture", lambda *a: pytest.fail("opened the video again"))
    np.testing.assert_array_equal(np.concatenate(list(fr.iter_chunks(seq, 3, cache=tmp_path / "c"))), first)


def test_cache_invalidated_by_an_edit_and_damage_rebuilt(tmp_path):
    seq = _folder(tmp_path / "f", 4)
    root = tmp_path / "c"
    list(fr.iter_chunks(seq, 2, cache=root))
    p = seq.frame_paths[1]
    cv2.imwrite(str(p), np.zeros((H, W, 3), np.uint8))
    os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns + 10**9))
    got = np.concatenate(list(fr.iter_chunks(seq, 2, cache=root)))
    assert got[1].max() == 0 and len(fr.cache_info(root)) == 2
    newest = fr.cache_info(root)[0].path
    newest.write_bytes(newest.read_bytes()[:-5])                 # a damaged entry is rebuilt
    np.testing.assert_array_equal(np.concatenate(list(fr.iter_chunks(seq, 2, cache=root))), got)
    assert newest.stat().st_size == fr.cache_info(root)[0].bytes and len(fr.cache_info(root)) == 2


def test_cache_writes_are_atomic(tmp_path, monkeypatch):
    seq = _folder(tmp_path / "f", 9)
    root = tmp_path / "c"
    g = fr.iter_chunks(seq, 2, cache=root)                       # stopped early: nothing kept
    next(g)
    g.close()
    assert not _files(root)
    list(fr.iter_chunks(seq, 2, start=1, cache=root))            # a partial read is not cached
    assert not _files(root)
    real = fr.decode_image
    seen = []

    def watch(path):                                             # no reader could see the entry mid-write
        seen.extend(q.name for q in _files(root) if q.name.endswith(".npy"))
        if path.name == "0006.png":
            raise DataError(f"{path}: cannot decode image")
        return real(path)

    monkeypatch.setattr(fr, "decode_image", watch)
    with pytest.raises(DataError, match="0006.png"):
        list(fr.iter_chunks(seq, 2, cache=root))
    assert not seen and not _files(root)                         # no .tmp left, no entry
    monkeypatch.undo()
    list(fr.iter_chunks(seq, 2, cache=root))
    assert [q.suffix for q in _files(root)] == [".npy"]


def test_cache_limit_lru_eviction_and_xla_untouched(tmp_path, monkeypatch):
    root = tmp_path / "c"
    (root / "xla").mkdir(parents=True)
    (root / "xla" / "program").write_bytes(b"x" * 10_000)
    seqs = [_folder(tmp_path / n, 10) for n in "ABCD"]
    size = 128 + 10 * H * W * 3                                  # header + frames
    monkeypatch.setenv("JAXSAL_CACHE_MAX", str(2 * size + 100))  # room for two entries
    assert fr.cache_limit() == 2 * size + 100
    for s in seqs[:2]:
        list(fr.iter_chunks(s, 4, cache=root))
    a, b = sorted(fr.cache_info(root), key=lambda e: e.name)
    assert a.bytes == b.bytes == size
    os.utime(a.path, (time.time() - 100, time.time() - 100))
    os.utime(b.path, (time.time() - 50, time.time() - 50))
    list(fr.iter_chunks(seqs[0], 4, cache=root))                 # a hit: A is now the most recent
    list(fr.iter_chunks(seqs[2], 4, cache=root))                 # C evicts B, the least recently used
    assert [e.name for e in fr.cache_info(root)] == ["C", "A"]
    total = sum(e.bytes for e in fr.cache_info(root))
    assert total <= fr.cache_limit()
    monkeypatch.setenv("JAXSAL_CACHE_MAX", str(size - 1))        # larger than the limit: not cached
    list(fr.iter_chunks(seqs[3], 4, cache=root))
    assert [e.name for e in fr.cache_info(root)] == ["C", "A"]
    monkeypatch.setenv("JAXSAL_CACHE_MAX", "0")                  # 0: off, reads included
    list(fr.iter_chunks(seqs[3], 4, cache=root))
    assert len(fr.cache_info(root)) == 2 and fr.cached_frames(seqs[0], cache_dir=root) is None
    decoded = []
    monkeypatch.setattr(fr, "decode_image", lambda p: decoded.append(p) or _frame(1))
    list(fr.iter_chunks(seqs[0], 4, cache=root))
    assert len(decoded) == 10
    assert (root / "xla" / "program").stat().st_size == 10_000


def test_cache_info_and_clear(tmp_path):
    root = tmp_path / "c"
    (root / "xla").mkdir(parents=True)
    (root / "xla" / "program").write_bytes(b"x" * 100)
    for n in "AB":
        list(fr.iter_chunks(_folder(tmp_path / n, 3), 2, cache=root))
    legacy = root / f"Old-{'0' * 24}.npy"                        # the first cache format, flat in the root
    np.save(legacy, np.zeros((2, H, W, 3), np.uint8))
    (root / "frames" / ".B-x.npy.tmp").write_bytes(b"live write")  # a write in progress
    abandoned = root / "frames" / ".A-y.npy.tmp"
    abandoned.write_bytes(b"dead")
    old = time.time() - 2 * 3600
    os.utime(abandoned, (old, old))
    info = fr.cache_info(root)
    assert sorted(e.name for e in info) == ["A", "B", "Old"]
    assert {e.name: e.frames for e in info}["Old"] == 2
    os.utime(legacy, (old, old))
    expected = legacy.stat().st_size + len(b"dead")
    assert fr.cache_clear(root, older_than=3600) == expected     # the old entry and the dead write
    assert sorted(e.name for e in fr.cache_info(root)) == ["A", "B"] and not abandoned.exists()
    sizes = sum(e.bytes for e in fr.cache_info(root))
    assert fr.cache_clear(root) == sizes and fr.cache_info(root) == []
    assert (root / "frames" / ".B-x.npy.tmp").exists() and (root / "xla" / "program").exists()
    assert fr.cache_clear(tmp_path / "never-made") == 0


def test_cache_clear_reports_bytes_freed(tmp_path):
    root = tmp_path / "c"
    list(fr.iter_chunks(_folder(tmp_path / "A", 3), 2, cache=root))
    (e,) = fr.cache_info(root)
    os.utime(e.path, (time.time() - 10, time.time() - 10))
    assert fr.cache_clear(root, older_than=datetime.timedelta(seconds=60)) == 0
    assert fr.cache_clear(root, older_than=5) == e.bytes and not e.path.exists()


@pytest.mark.parametrize("text, value", [("", fr.DEFAULT_CACHE_MAX), ("0", 0), ("12345", 12345), ("2G", 2 * 2**30),
                                         ("500M", 500 * 2**20), ("1.5GiB", 3 * 2**29), ("64k", 65536), (" 4 GB ", 4 * 2**30)])
def test_cache_limit_parsing(monkeypatch, text, value):
    monkeypatch.setenv("JAXSAL_CACHE_MAX", text)
    assert fr.cache_limit() == value


def test_cache_limit_bad_value(monkeypatch):
    monkeypatch.setenv("JAXSAL_CACHE_MAX", "lots")
    with pytest.raises(DataError, match=r"JAXSAL_CACHE_MAX: cannot read 'lots' as a size"):
        fr.cache_limit()


def test_decode_image_is_shared(tmp_path):
    seq = _folder(tmp_path / "f", 1)
    np.testing.assert_array_equal(ds.decode_image(seq.frame_paths[0]), fr.decode_image(seq.frame_paths[0]))
    np.testing.assert_array_equal(fr.decode_image(str(seq.frame_paths[0])), _frame(1))


def test_chunk_arrays_are_reused_only_when_nobody_holds_them(tmp_path):
    import weakref

    arrays = fr._Arrays(keep=4)
    a = arrays.empty((2, H, W, 3))
    b = arrays.empty((2, H, W, 3))
    assert b is not a
    view = a[1:]
    old = weakref.ref(a)
    del a
    c = arrays.empty((2, H, W, 3))
    assert c is not old() and c is not b                         # a view still refers to it
    del view
    assert arrays.empty((2, H, W, 3)) is old()
    seq = _folder(tmp_path / "f", 12)                            # a consumer that keeps every chunk
    kept = list(fr.iter_chunks(seq, 2, prefetch=1))
    np.testing.assert_array_equal(np.concatenate(kept), np.stack([_frame(i) for i in range(1, 13)]))


# ------------------------------------------------------------------ chunk size and the decoder's priority
def test_chunk_for_follows_the_frame_size():
    assert fr.chunk_for(360, 640) == 32 and fr.chunk_for(240, 320) == 32
    assert fr.chunk_for(720, 1280) == 8
    assert fr.chunk_for(1080, 1920) == 3
    assert fr.chunk_for(48, 64, 4) == 4  # never more than asked
    assert fr.chunk_for(5000, 8000) == 1  # never less than one frame
    with pytest.raises(ValueError, match="positive"):
        fr.chunk_for(0, 640)


def _priority() -> int:
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread scheduling priority is Linux's")
def test_decoding_runs_at_the_lowest_priority_and_the_caller_keeps_its_own(tmp_path, monkeypatch):
    seen = []
    decode = fr.decode_image

    def spy(path):
        seen.append(_priority())
        return decode(path)

    monkeypatch.setattr(fr, "decode_image", spy)
    mine = _priority()
    seq = _folder(tmp_path / "f", 5)
    assert sum(len(c) for c in fr.iter_chunks(seq, 2, workers=2)) == 5
    assert seen == [19] * 5  # the pool's threads inherit the stream thread's priority
    assert _priority() == mine
    seen.clear()
    assert sum(len(c) for c in fr.iter_chunks(seq, 2, prefetch=0)) == 5  # decoded in the caller's thread
    assert seen == [mine] * 5
