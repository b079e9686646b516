"""``jaxsal sweep`` end to end on tiny generated sequences: tables, skipped configurations,
one-line errors, a real kill and resume, and the persistent compilation cache."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from jaxsal.cli import main
from jaxsal.synthetic import synthetic_clip

SWEEP = """
[sweep]
mode = "color"
particles = 24
batch = 2
[params]
lam = [10.0, 25.0, nan]
sigma_pos = [0.15, 0.3]
"""


def _write_seq(root, name, seed, n_frames):
    clip = synthetic_clip(seed=seed, n_frames=n_frames, height=48, width=64, occlusion=None)
    d = root / name
    (d / "img").mkdir(parents=True)
    for t, f in enumerate(clip.frames):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f[..., ::-1])
    (d / "groundtruth_rect.txt").write_text("".join(f"{x:g},{y:g},{w:g},{h:g}\n" for x, y, w, h in clip.boxes))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweepdata")
    for i, n in enumerate((12, 40, 60)):
        _write_seq(root, f"S{i}", seed=i, n_frames=n)
    grid = root / "sweep.toml"
    grid.write_text(SWEEP)
    return root, grid


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # One cache for the module: later runs load the compiled programs.
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path_factory.getbasetemp() / "sweep-cache"))


def _one_line_error(capsys, needle):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("jaxsal: error:") and needle in err[0], err[0]


def test_sweep_writes_tables_and_skips_bad_configurations(data, tmp_path, capsys):
    root, grid = data
    out = tmp_path / "out"
    assert main(["sweep", str(root), "--grid", str(grid), "--out", str(out), "--per-frame", "--plot", str(tmp_path / "plots")]) == 0
    cap = capsys.readouterr()
    assert "skipped config 4 (lam=nan sigma_pos=0.15): lam is NaN" in cap.err
    assert "best by mean_auc" in cap.out and "compile" in cap.out
    doc = json.loads((out / "results.json").read_text())
    rows = doc["configurations"]
    assert len(rows) == 4 and [r["rank"] for r in rows] == [1, 2, 3, 4]
    assert sorted(r["config"] for r in rows) == [0, 1, 2, 3]
    assert doc["best"] == rows[0] and rows[0]["mean_auc"] >= rows[-1]["mean_auc"]
    assert [s["config"] for s in doc["skipped"]] == [4, 5]
    assert doc["sequences"] == ["S0", "S1", "S2"] and doc["swept"] == ["lam", "sigma_pos"]
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert csv_lines[0].startswith("rank,config,id,lam,sigma_pos,mean_auc") and len(csv_lines) == 5
    rec = json.loads(next((out / "runs" / "S2").glob("*.json")).read_text())
    assert len(rec["iou"]) == 60
    assert {p.name for p in (tmp_path / "plots").iterdir()} == {"sweep_lam.png", "sweep_sigma_pos.png"}
    # Same command again: nothing runs, same table.
    assert main(["sweep", str(root), "--grid", str(grid), "--out", str(out), "--per-frame"]) == 0
    assert "0 programs" in capsys.readouterr().out
    assert json.loads((out / "results.json").read_text())["configurations"] == rows
    # Cross-validated, from the same stored results (nothing runs): leave one sequence out.
    assert main(["sweep", str(root), "--grid", str(grid), "--out", str(out), "--per-frame", "--folds", "3"]) == 0
    cap = capsys.readouterr()
    assert "0 programs" in cap.out and "cross-validated auc (3 folds, seed 0)" in cap.out
    cv = json.loads((out / "results.json").read_text())["cross_validation"]
    assert sorted(sum(cv["folds"], [])) == ["S0", "S1", "S2"] and len(cv["chosen"]) == 3
    by_index = {r["config"]: r for r in rows}
    for held, chosen in zip(cv["folds"], cv["chosen"]):
        (name,) = held
        train = [s for s in ("S0", "S1", "S2") if s != name]
        best = max(sorted(by_index), key=lambda c: sum(by_index[c][f"auc:{t}"] for t in train))
        assert chosen == best  # chosen on the other sequences only
        assert cv["per_sequence"][name] == pytest.approx(by_index[chosen][f"auc:{name}"])
    assert cv["final"] == rows[0]["config"] and cv["final_params"] == {k: rows[0][k] for k in ("lam", "sigma_pos")}
    assert main(["sweep", str(root), "--grid", str(grid), "--out", str(out), "--folds", "4"]) == 2
    _one_line_error(capsys, "--folds 4: only 3 sequences")


@pytest.mark.parametrize(("text", "needle"), [
    ("[sweep]\nmdoe = 'full'\n", "mdoe"),
    ("[params]\nlamm = [1.0]\n", "lamm"),
    ("[params]\nlam = 'big'\n", "lam"),
    ("[sweep]\nparticles = 1.5\n", "particles"),
    ("[params\n", "invalid TOML"),
])
def test_bad_sweep_files_are_one_line_errors(data, tmp_path, capsys, text, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert main(["sweep", str(data[0]), "--grid", str(bad), "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, needle)
    assert not (tmp_path / "o").exists()


def test_sweep_argument_errors(data, tmp_path, capsys):
    root, grid = data
    assert main(["sweep", str(root), "--grid", str(tmp_path / "missing.toml")]) == 2
    _one_line_error(capsys, "missing.toml")
    allnan = tmp_path / "nan.toml"
    allnan.write_text("[params]\nlam = [nan]\n")
    assert main(["sweep", str(root), "--grid", str(allnan), "--out", str(tmp_path / "o")]) == 2
    assert "every configuration is invalid" in capsys.readouterr().err
    other = tmp_path / "seqs.toml"
    other.write_text("[sweep]\nsequences = ['S0', 'Nope']\n")
    assert main(["sweep", str(root), "--grid", str(other)]) == 2
    _one_line_error(capsys, "Nope")
    assert main(["sweep", str(root), "--grid", str(grid), "--process-id", "1"]) == 2
    _one_line_error(capsys, "need --distributed")
    assert main(["sweep", str(tmp_path / "nodata"), "--grid", str(grid)]) == 2
    _one_line_error(capsys, "nodata")
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["sweep", str(root), "--grid", str(grid), "--out", str(blocker / "out")]) == 2
    _one_line_error(capsys, "--out")
    with pytest.raises(SystemExit) as e:
        main(["sweep", str(root), "--grid", str(grid), "--distributed", "--coordinator", "host0"])
    assert e.value.code == 2
    assert "HOST:PORT" in capsys.readouterr().err


def _sweep_cmd(root, grid, out):
    return [sys.executable, "-m", "jaxsal.cli", "sweep", str(root), "--grid", str(grid), "--out", str(out)]


def test_killed_sweep_resumes_to_the_same_results(data, tmp_path):
    root, grid = data
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    full = subprocess.run(_sweep_cmd(root, grid, tmp_path / "full"), env=env, capture_output=True, text=True, timeout=300, check=False)
    assert full.returncode == 0, full.stderr[-2000:]
    out = tmp_path / "killed"
    # Killed from a hook right after the 6th result file is written (mid-way through the second sequence).
    child = [sys.executable, str(Path(__file__).with_name("kill_child.py")), "6", "--", *_sweep_cmd(root, grid, out)[3:]]
    proc = subprocess.run(child, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    finished = list((out / "runs").glob("*/*.json"))
    assert len(finished) == 6  # the ones written before the kill, whole
    assert not (out / "results.csv").exists()
    again = subprocess.run(_sweep_cmd(root, grid, out), env=env, capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming" in again.stderr
    # Same shapes as the first run: every program comes from JAX's persistent compilation cache.
    m = re.search(r"\((\d+) programs, (\d+) from the persistent cache\)", again.stdout)
    assert m and int(m.group(1)) > 0 and m.group(1) == m.group(2), again.stdout
    assert (out / "results.csv").read_text() == (tmp_path / "full" / "results.csv").read_text()
    a = json.loads((out / "results.json").read_text())["configurations"]
    assert a == json.loads((tmp_path / "full" / "results.json").read_text())["configurations"]


def test_two_processes_on_loopback_write_what_one_process_does(data, tmp_path):
    """`jaxsal sweep --distributed`, 2 processes x 1 device with gloo, against 1 process with 2 devices
    (the same 2-device mesh): identical tables, written once by process 0."""
    import socket

    root, grid = data
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    one = subprocess.run(_sweep_cmd(root, grid, tmp_path / "one"), capture_output=True, text=True, timeout=300, check=False,
                         env={**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    assert one.returncode == 0, one.stderr[-2000:]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    dist = ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    env1 = {**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    procs = [subprocess.Popen([*_sweep_cmd(root, grid, tmp_path / "two"), *dist, "--process-id", str(i)], env=env1,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in (0, 1)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
    assert "2 device(s) in 2 process(es)" in outs[0][0] and "sweep:" not in outs[1][0]  # only process 0 reports
    assert (tmp_path / "two" / "results.csv").read_text() == (tmp_path / "one" / "results.csv").read_text()
