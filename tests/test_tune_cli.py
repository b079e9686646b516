"""``jaxsal tune`` end to end on a tiny generated OTB-layout dataset: tables, folds, resume, one-line errors.

The tracker shape is test_tune.py's (preset ``color``, N = 8, 48x64, 6 frames, 9
starts, the same four names), so with both files in one session the programs
come from the persistent compilation cache that test_tune.py filled.
"""

import json
import os
import socket
import subprocess
import sys

import cv2
import jax
import numpy as np
import pytest

from jaxsal import sweep
from jaxsal.cli import main
from jaxsal.synthetic import synthetic_clip
from jaxsal.tune import descent

PARAMS = "lam,lam_ring,sigma_scale,sigma_pos"
COMMON = ["--particles", "8", "--starts", "9", "--max-frames", "6", "--params", PARAMS]


def _write_seq(root, name, seed):
    clip = synthetic_clip(seed=seed, n_frames=48, height=48, width=64, occlusion=None)
    d = root / name
    (d / "img").mkdir(parents=True)
    for t, f in enumerate(clip.frames[:8]):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f[..., ::-1])
    (d / "groundtruth_rect.txt").write_text("".join(f"{x:g},{y:g},{w:g},{h:g}\n" for x, y, w, h in clip.boxes[:8]))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("tunedata")
    for i in (1, 2):
        _write_seq(root, f"S{i}", seed=i)
    return root


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    from jax.experimental.compilation_cache import compilation_cache as cc

    monkeypatch.setenv("JAXSAL_JAX_CACHE", str(tmp_path_factory.getbasetemp() / "tune-xla"))
    prev = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    cc.reset_cache()  # the CLI turns the cache on; an earlier compile in this process must not have settled it off
    yield
    jax.config.update("jax_compilation_cache_dir", prev[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", prev[1])
    cc.reset_cache()


def _one_line_error(capsys, *needles):
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.startswith("jaxsal")]
    assert len(err) == 1, err
    assert err[0].startswith("jaxsal: error:"), err[0]
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


def test_tune_cross_validated_tables_and_resume(data, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["tune", str(data), *COMMON, "--steps", "2", "--lr", "0.2", "--folds", "2", "--out", str(out)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "cross-validated AUC (2 folds, seed 0)" in cap.out and "best: step" in cap.out
    doc = json.loads((out / "results.json").read_text())
    rows = doc["configurations"]
    assert len(rows) == 3 * 9 and [r["rank"] for r in rows] == list(range(1, 28))  # iterates 0..2 of 9 starts
    assert rows[0]["mean_auc"] == max(r["mean_auc"] for r in rows) and doc["swept"] == PARAMS.split(",")
    assert doc["histogram_gradient"] == "none"  # the default (tune.md: bilinear histograms descend no better)
    assert {r["scored_by"] for r in rows} == {"gradient", "evaluate"}
    cv = doc["cross_validation"]
    names = ["S1", "S2"]
    assert cv["folds"] == [[names[j] for j in f] for f in sweep.folds(2, 2, 0)]  # jaxsal sweep --folds 2's folds
    for held, fs, chosen in zip(cv["folds"], cv["fold_searches"], cv["chosen_params"]):
        assert fs["sequences"] == [n for n in names if n not in held] and fs["best"] == chosen
    assert set(cv["per_sequence"]) == set(names)
    assert doc["cost"]["gradient_frames"] == 2 * 2 * 9 * 5 + 2 * 2 * 9 * 5  # 2 fold searches + the all-data search
    assert (out / "results.csv").read_text().splitlines()[0].startswith("rank,config,id,lam,lam_ring,sigma_scale,sigma_pos")
    assert sorted(p.name for p in (out / "tune").iterdir()) == ["all.json", "fold-0.json", "fold-1.json"]
    # The same command again resumes from the checkpoints and the store: nothing is compiled or run.
    assert main(argv) == 0
    again = capsys.readouterr().out
    assert "(0 programs)" in again
    assert json.loads((out / "results.json").read_text())["configurations"] == rows


def test_tune_screen_scores_the_pool_first(data, tmp_path, capsys):
    # --screen K: K starts (the preset first) scored by true AUC, the descent from the best --starts of them.
    out = tmp_path / "screen"
    assert main(["tune", str(data), *COMMON, "--screen", "10", "--steps", "0", "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert "from 9 starts (the best of 10)" in cap and "the preset's values:" in cap
    doc = json.loads((out / "results.json").read_text())
    rows = doc["configurations"]
    screen = {r["start"]: r for r in rows if r["scored_by"] == "screen"}
    assert sorted(screen) == list(range(10)) and all(r["step"] == -1 for r in screen.values())
    assert len(doc["starts"]) == 10 and doc["screen"] == 10
    ranked = sorted(range(10), key=lambda i: (-screen[i]["mean_auc"], i))
    assert doc["screened"] == ranked[:9]  # the pool's best 9, best first
    # The pool's scoring is all: step 0's settings are the screened rows (to float32 round-off), not scored again.
    assert doc["cost"] == {"gradient_frames": 0, "forward_frames": 10 * 2 * 5}
    assert len(rows) == 10 and rows[0]["mean_auc"] == screen[ranked[0]]["mean_auc"]
    # `--distributed` (one process here; the sweep's tests run two): nothing before jax.distributed.initialize may
    # start the XLA backend (checking the names once did), and the tables are the plain run's.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    argv = [sys.executable, "-m", "jaxsal.cli", "tune", str(data), *COMMON, "--screen", "10", "--steps", "0",
            "--out", str(tmp_path / "dist"), "--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "1",
            "--process-id", "0"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, check=False,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "in 1 process(es)" in proc.stdout
    assert (tmp_path / "dist" / "results.csv").read_text() == (out / "results.csv").read_text()


@pytest.mark.parametrize(("params", "needles"), [
    ("lam,lamm", ["--params", "unknown parameter 'lamm'", "did you mean 'lam'"]),
    ("lam,n_particles", ["n_particles is a TrackerConfig field", "not a float parameter"]),
    ("lam,w_motion", ["cannot reach w_motion", "binned saliency map", "--mode color"]),
    ("lam_saliency", ["cannot reach lam_saliency", "saliency term is off"]),
])
def test_tune_bad_names_are_one_line_errors(data, tmp_path, capsys, params, needles):
    assert main(["tune", str(data), "--params", params, "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, *needles)
    assert not (tmp_path / "o").exists()  # nothing written before the names were checked


def test_tune_empty_name_is_a_usage_error(data, capsys):
    with pytest.raises(SystemExit) as e:
        main(["tune", str(data), "--params", "lam,,sigma_pos"])
    assert e.value.code == 2
    assert "--params must be comma-separated" in capsys.readouterr().err


def test_tune_other_bad_input(data, tmp_path, capsys):
    assert main(["tune", str(data), *COMMON, "--folds", "3", "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, "--folds 3: only 2 sequences")
    assert main(["tune", str(tmp_path / "nodata"), *COMMON]) == 2
    _one_line_error(capsys, "nodata")
    assert main(["tune", str(data), *COMMON, "--sequences", "S1", "Nope"]) == 2
    _one_line_error(capsys, "Nope")
    assert main(["tune", str(data), *COMMON, "--screen", "4", "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, "--screen 4: must be at least --starts (9)")


def test_tune_nan_gradient_stops_with_a_message_and_keeps_results(data, tmp_path, capsys, monkeypatch):
    real = descent.value_and_grad
    calls = []

    def poisoned(*args, **kwargs):  # step 1's gradient of sigma_pos is NaN for start 3
        out = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            grad = np.array(out.grad)
            grad[3, 3] = np.nan
            out = out._replace(grad=grad)
        return out

    monkeypatch.setattr(descent, "value_and_grad", poisoned)
    out = tmp_path / "out"
    assert main(["tune", str(data), *COMMON, "--sequences", "S1", "--steps", "3", "--out", str(out)]) == 2
    line = _one_line_error(capsys, "step 1: the gradient of sigma_pos is NaN (start 3, sequence S1)",
                           "keeping the iterates found so far", str(out / "results.csv"))
    assert "Traceback" not in line
    doc = json.loads((out / "results.json").read_text())
    assert doc["stopped"].startswith("step 1: the gradient of sigma_pos is NaN")
    steps = sorted({r["step"] for r in doc["configurations"]})
    assert steps == [0, 1] and len(doc["configurations"]) == 18  # step 0 (from its pass) and step 1 (scored)
    assert len(doc["losses"]) == 1  # one update applied before the NaN


def test_histogram_gradient_choices_are_the_configs():
    import argparse

    from jaxsal.cli import tune as cli_tune
    from jaxsal.config import HISTOGRAM_GRADIENTS

    parser = argparse.ArgumentParser()
    cli_tune.add_parsers(parser.add_subparsers())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["tune"]
    opt = next(a for a in sub._actions if "--histogram-gradient" in a.option_strings)
    assert tuple(opt.choices) == HISTOGRAM_GRADIENTS and opt.default == "none"
