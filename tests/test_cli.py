"""The command line on tiny generated sequences: results, and one-line errors with exit 2."""

import json

import cv2
import numpy as np
import pytest

from jaxsal.cli import main
from jaxsal.synthetic import synthetic_clip


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    clip = synthetic_clip(seed=2, n_frames=6, height=48, width=64, occlusion=None)
    d = root / "Tiny"
    (d / "img").mkdir(parents=True)
    for t, f in enumerate(clip.frames):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f[..., ::-1])
    (d / "groundtruth_rect.txt").write_text("".join(f"{x:g},{y:g},{w:g},{h:g}\r\n" for x, y, w, h in clip.boxes))
    return root


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "cache"))


def _one_line_error(capsys, needle):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("jaxsal: error:") and needle in err[0], err[0]
    assert "Traceback" not in err[0]


def test_track_writes_boxes(seq_dir, tmp_path, capsys):
    # the program test_eval_writes_otb_layout runs too (a video records the particles, another
    # program: test_track_video_draws_the_particles reads one back frame by frame)
    out = tmp_path / "boxes.txt"
    assert main(["track", str(seq_dir / "Tiny"), "--particles", "32", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 6 and all(len(line.split(",")) == 4 for line in lines)
    assert "AUC" in capsys.readouterr().out


def test_eval_writes_otb_layout(seq_dir, tmp_path, capsys):
    res = tmp_path / "results"
    assert main(["eval", str(seq_dir), "--particles", "32", "--results", str(res), "--plot", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "success.png").stat().st_size > 0 and (tmp_path / "plots" / "precision.png").is_file()
    boxes = (res / "jaxsal-full" / "Tiny.txt").read_text().splitlines()
    times = (res / "jaxsal-full" / "times" / "Tiny_time.txt").read_text().splitlines()
    assert len(boxes) == len(times) == 6
    report = json.loads((res / "report.json").read_text())
    assert "Tiny" in report["trackers"]["jaxsal-full"]["per_sequence"]
    assert "mean" in capsys.readouterr().out


def test_eval_plot_without_matplotlib_says_how_to_install(seq_dir, tmp_path, capsys, monkeypatch):
    import jaxsal.plots

    def missing():
        raise jaxsal.plots.PlotUnavailable("plotting needs matplotlib: pip install 'jaxsal[plot]'")

    monkeypatch.setattr(jaxsal.plots, "pyplot", missing)
    assert main(["eval", str(seq_dir), "--results", str(tmp_path / "r"), "--plot", str(tmp_path / "p")]) == 2
    _one_line_error(capsys, "jaxsal[plot]")
    assert not (tmp_path / "r").exists()  # refused before any work


def test_image_folder_needs_init(seq_dir, tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for p in sorted((seq_dir / "Tiny" / "img").iterdir()):
        (folder / p.name).write_bytes(p.read_bytes())
    assert main(["track", str(folder)]) == 2
    _one_line_error(capsys, "--init")


@pytest.mark.parametrize(
    "argv_tail, needle",
    [
        (["--init", "500,500,10,10"], "outside"),
    ],
)
def test_bad_init(seq_dir, capsys, argv_tail, needle):
    assert main(["track", str(seq_dir / "Tiny"), *argv_tail]) == 2
    _one_line_error(capsys, needle)


@pytest.mark.parametrize("init, needle", [("5,5,0,10", "w,h > 0"), ("5,5,abc,10", "abc"), ("1,2,3", "x,y,w,h"), ("nan,1,2,3", "finite")])
def test_malformed_init_exit_2(seq_dir, capsys, init, needle):
    with pytest.raises(SystemExit) as exc:
        main(["track", str(seq_dir / "Tiny"), "--init", init])
    assert exc.value.code == 2
    _one_line_error(capsys, needle)


@pytest.mark.parametrize("argv_tail, needle", [(["--particles", "0"], "--particles"), (["--particles", "-3"], "--particles"),
                                               (["--mode", "nope"], "nope")])
def test_bad_options_exit_2(seq_dir, capsys, argv_tail, needle):
    with pytest.raises(SystemExit) as exc:
        main(["track", str(seq_dir / "Tiny"), *argv_tail])
    assert exc.value.code == 2
    _one_line_error(capsys, needle)


def test_missing_and_empty_inputs(tmp_path, capsys):
    assert main(["track", str(tmp_path / "nowhere")]) == 2
    _one_line_error(capsys, "nowhere")
    empty = tmp_path / "Empty"
    (empty / "img").mkdir(parents=True)
    (empty / "groundtruth_rect.txt").write_text("1,1,5,5\n")
    assert main(["track", str(empty)]) == 2
    _one_line_error(capsys, "Empty")
    assert main(["eval", str(tmp_path / "nodata")]) == 2
    _one_line_error(capsys, "nodata")


@pytest.mark.parametrize("gt, needle", [("1,2,3\n", ":1"), ("1,2,3,x\n", "x"), ("1,2,3,4\n1,2\n", ":2")])
def test_bad_groundtruth(tmp_path, capsys, gt, needle):
    d = tmp_path / "Bad"
    (d / "img").mkdir(parents=True)
    img = np.zeros((16, 16, 3), np.uint8)
    for t in range(2):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), img)
    (d / "groundtruth_rect.txt").write_text(gt)
    assert main(["track", str(d)]) == 2
    _one_line_error(capsys, needle)


def test_saliency_default_input(tmp_path, capsys):
    out = tmp_path / "maps"
    assert main(["saliency", "--out", str(out), "--frames", "2"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 8 and any(n.endswith("_fused.png") for n in names)


def _sequence(root, name, frames, gt_text):
    d = root / name
    (d / "img").mkdir(parents=True)
    for t, f in enumerate(frames):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f)
    (d / "groundtruth_rect.txt").write_text(gt_text)
    return d


def _frames(n=3, h=32, w=40, channels=3):
    rng = np.random.default_rng(0)
    shape = (h, w) if channels == 1 else (h, w, channels)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


GT3 = "5,5,12,10\n6,6,12,10\n7,7,12,10\n"


def test_bad_frames_through_the_cli(tmp_path, capsys):
    d = _sequence(tmp_path, "Unreadable", _frames(), GT3)
    (d / "img" / "0002.png").write_bytes(b"not an image at all")
    assert main(["track", str(d), "--particles", "16", "--mode", "color"]) == 2
    _one_line_error(capsys, "0002.png")

    d = _sequence(tmp_path, "Truncated", _frames(), GT3)
    ok, jpg = cv2.imencode(".jpg", _frames(1)[0])
    for p in (d / "img").iterdir():
        p.unlink()
    for t in range(3):
        data = jpg.tobytes()
        (d / "img" / f"{t + 1:04d}.jpg").write_bytes(data if t != 1 else data[: len(data) // 2])
    assert main(["track", str(d), "--particles", "16", "--mode", "color"]) == 2
    _one_line_error(capsys, "0002.jpg")

    mixed = _frames(2) + _frames(1, h=20, w=20)
    d = _sequence(tmp_path, "Mixed", mixed, GT3)
    assert main(["track", str(d), "--particles", "16", "--mode", "color"]) == 2
    _one_line_error(capsys, "0003.png")


def test_video_that_will_not_open(tmp_path, capsys):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00" * 1000)
    assert main(["track", str(bad), "--init", "1,1,5,5"]) == 2
    _one_line_error(capsys, "broken.mp4")


@pytest.mark.parametrize("channels", [1, 4])
def test_grayscale_and_rgba_frames_are_converted(tmp_path, capsys, channels):
    d = _sequence(tmp_path, f"C{channels}", _frames(channels=channels), GT3)
    assert main(["track", str(d), "--particles", "16", "--mode", "color"]) == 0
    assert "AUC" in capsys.readouterr().out


def test_nan_rows_and_short_groundtruth_are_evaluated_like_the_toolkit(tmp_path, capsys):
    # frame 2's GT is NaN (an invalid frame, not an error); 4 frames but 3 GT rows: frames 1..3
    d = _sequence(tmp_path, "Quirks", _frames(4), "5,5,12,10\nNaN,NaN,NaN,NaN\n7,7,12,10\n")
    out = tmp_path / "b.txt"
    assert main(["track", str(d), "--particles", "16", "--mode", "color", "--out", str(out)]) == 0
    assert len(out.read_text().splitlines()) == 3


def _plain_sequence(root, n=5):
    """Grey frames with a red square moving right: no pixel near the particle colour."""
    d = root / "Plain"
    (d / "img").mkdir(parents=True)
    gt = []
    for t in range(n):
        f = np.full((48, 64, 3), 110, np.uint8)
        x, y = 14 + 2 * t, 18
        f[y : y + 12, x : x + 12] = (40, 40, 220)  # BGR: red
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f)
        gt.append((x + 1, y + 1, 12, 12))
    (d / "groundtruth_rect.txt").write_text("".join(f"{x},{y},{w},{h}\n" for x, y, w, h in gt))
    return d, np.array(gt, float)


def _particle_pixels(bgr):
    """Pixels near jaxsal.video's particle colour (RGB 90, 160, 255), after video compression."""
    b, r = bgr[..., 0].astype(int), bgr[..., 2].astype(int)
    return (b > 170) & (b - r > 60)


def test_track_video_draws_the_particles(tmp_path, capsys):
    d, gt = _plain_sequence(tmp_path)
    assert not any(_particle_pixels(cv2.imread(str(p))).any() for p in sorted((d / "img").iterdir()))
    video = tmp_path / "x.mp4"
    # the motion noise the bounds below assume (the preset's cross-validated values spread wider)
    noise = ["--param", "sigma_pos=0.15", "--param", "velocity=0.1"]
    assert main(["track", str(d), "--particles", "16", "--mode", "color", *noise, "--video", str(video)]) == 0
    cap = cv2.VideoCapture(str(video))
    n = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        ys, xs = np.nonzero(_particle_pixels(bgr))
        assert len(xs) >= 5, f"frame {n}: no particles drawn"
        # the dots lie around the target, not somewhere else in the frame
        x, y, w, h = gt[n]
        assert xs.min() >= x - 1 - w and xs.max() <= x - 1 + 2 * w and ys.min() >= y - 1 - h and ys.max() <= y - 1 + 2 * h
        n += 1
    assert n == len(gt)


def test_track_records_particles_only_for_a_video(seq_dir, tmp_path, monkeypatch):
    import jaxsal.runner

    class Seen(Exception):
        pass

    def spy(key, config, *args, **kwargs):
        raise Seen(config.record_particles)

    monkeypatch.setattr(jaxsal.runner, "run_sequence", spy)
    for tail, recorded in ((["--out", str(tmp_path / "b.txt")], False), (["--video", str(tmp_path / "v.mp4")], True)):
        with pytest.raises(Seen) as exc:
            main(["track", str(seq_dir / "Tiny"), *tail])
        assert exc.value.args == (recorded,)


# --------------------------------------------------------------------------- several targets, streams, cache


def test_several_targets_in_one_run(seq_dir, tmp_path, capsys):
    out, video = tmp_path / "t.txt", tmp_path / "t.mp4"
    argv = ["track", str(seq_dir / "Tiny"), "--particles", "16", "--mode", "color", "--init", "10,10,12,10",
            "--init", "30,20,10,10", "--out", str(out), "--video", str(video)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "2 target(s)" in text and "AUC" not in text  # no ground truth for targets given by hand
    for k in (1, 2):
        lines = (tmp_path / f"t.{k}.txt").read_text().splitlines()
        assert len(lines) == 6
    first = [float(v) for v in (tmp_path / "t.2.txt").read_text().splitlines()[0].split(",")]
    np.testing.assert_allclose(first, [30, 20, 10, 10], atol=1e-3)
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    assert main(["track", str(seq_dir / "Tiny"), "--init", "10,10,12,10", "--init", "900,900,5,5"]) == 2
    _one_line_error(capsys, "(target 2): initial box")


def test_a_bad_frame_mid_stream_keeps_the_boxes_before_it(tmp_path, capsys):
    d = _sequence(tmp_path, "Late", _frames(9), "".join(f"{5 + t},5,12,10\n" for t in range(9)))
    (d / "img" / "0007.png").write_bytes(b"broken")
    out = tmp_path / "late.txt"
    assert main(["track", str(d), "--particles", "16", "--mode", "color", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "0007.png" in err[0] and "6 frames before it" in err[0], err
    assert len(out.read_text().splitlines()) == 6  # frames 1..6 were tracked and written


def test_output_that_cannot_be_written_and_too_few_particles(seq_dir, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["track", str(seq_dir / "Tiny"), "--out", str(blocker / "x.txt")]) == 2
    _one_line_error(capsys, "--out")
    assert main(["track", str(seq_dir / "Tiny"), "--particles", "3"]) == 2
    _one_line_error(capsys, "--particles 3")


def test_cache_command(seq_dir, tmp_path, capsys, monkeypatch):
    from jaxsal import datasets

    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "c"))
    monkeypatch.delenv("JAXSAL_JAX_CACHE_MAX", raising=False)
    assert main(["cache"]) == 0
    assert "0 entries" in capsys.readouterr().out
    datasets.load_frames(datasets.load_sequence(seq_dir / "Tiny"), cache=True)
    (tmp_path / "c" / "xla").mkdir(parents=True)
    (tmp_path / "c" / "xla" / "prog").write_bytes(b"0" * 100)
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert "1 entries" in out and "Tiny" in out and "100 B" in out
    assert "compiled programs" in out and "100 B of 1.0 GiB" in out  # the compilation cache's bound
    assert main(["cache", "--clear"]) == 0
    assert "freed" in capsys.readouterr().out
    assert (tmp_path / "c" / "xla" / "prog").is_file()  # compiled programs are left alone
    assert main(["cache"]) == 0 and "0 entries" in capsys.readouterr().out
    assert main(["cache", "--older-than", "3"]) == 2
    _one_line_error(capsys, "--older-than needs --clear")


def test_compile_cache_is_bounded_and_can_be_turned_off(tmp_path, monkeypatch):
    import jax

    from jaxsal.cli.common import enable_compile_cache
    from jaxsal.datasets import DataError
    from jaxsal.frames import DEFAULT_COMPILE_CACHE_MAX

    names = ("jax_compilation_cache_dir", "jax_compilation_cache_max_size", "jax_persistent_cache_min_compile_time_secs")
    before = {n: getattr(jax.config, n) for n in names}
    try:
        monkeypatch.setenv("JAXSAL_JAX_CACHE", str(tmp_path / "xla"))
        monkeypatch.delenv("JAXSAL_JAX_CACHE_MAX", raising=False)
        monkeypatch.delenv("JAXSAL_EXPORTED", raising=False)  # the command's default: on
        (tmp_path / "xla").mkdir()
        old = tmp_path / "xla" / "jit_f-0123abcd-cache"  # an entry written without a bound: no access time
        old.write_bytes(b"program")
        enable_compile_cache()
        # JAX's bounded cache reads every entry's access time; the old entry gets its modification time
        atime = tmp_path / "xla" / "jit_f-0123abcd-atime"
        assert int.from_bytes(atime.read_bytes(), "little") == old.stat().st_mtime_ns
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
        assert jax.config.jax_compilation_cache_max_size == DEFAULT_COMPILE_CACHE_MAX == 2**30
        # the tracker's exported programs go with it (jaxsal.exported), unless $JAXSAL_EXPORTED=0
        from jaxsal import exported

        assert exported.directory() == tmp_path / "xla" / "exported"
        exported.disable()
        monkeypatch.setenv("JAXSAL_EXPORTED", "0")
        enable_compile_cache()
        assert exported.directory() is None
        monkeypatch.delenv("JAXSAL_EXPORTED")
        monkeypatch.setenv("JAXSAL_JAX_CACHE_MAX", "200M")
        enable_compile_cache()
        assert jax.config.jax_compilation_cache_max_size == 200 * 2**20
        jax.config.update("jax_compilation_cache_dir", before["jax_compilation_cache_dir"])
        monkeypatch.setenv("JAXSAL_JAX_CACHE", str(tmp_path / "other"))
        monkeypatch.setenv("JAXSAL_JAX_CACHE_MAX", "0")  # none kept: the cache is left as it was
        enable_compile_cache()
        assert jax.config.jax_compilation_cache_dir == before["jax_compilation_cache_dir"]
        monkeypatch.setenv("JAXSAL_JAX_CACHE_MAX", "lots")
        with pytest.raises(DataError, match="JAXSAL_JAX_CACHE_MAX: cannot read 'lots'"):
            enable_compile_cache()
    finally:
        for n, v in before.items():
            jax.config.update(n, v)
