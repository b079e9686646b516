"""``--param NAME=VALUE`` / ``--params FILE`` / ``--rank K`` of ``jaxsal track`` and ``jaxsal eval``.

Every bad value is one line ``jaxsal: error: ...`` naming the flag and the
parameter, exit 2, before any tracking; the values used are recorded in the
result files (``OUT.params.json`` of ``track``, ``report.json`` of ``eval``).
"""

import json

import cv2
import pytest

from jaxsal.cli import main
from jaxsal.synthetic import synthetic_clip


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    clip = synthetic_clip(seed=3, n_frames=4, height=48, width=64, occlusion=None)
    d = root / "Tiny"
    (d / "img").mkdir(parents=True)
    for t, f in enumerate(clip.frames):
        cv2.imwrite(str(d / "img" / f"{t + 1:04d}.png"), f[..., ::-1])
    (d / "groundtruth_rect.txt").write_text("".join(f"{x:g},{y:g},{w:g},{h:g}\n" for x, y, w, h in clip.boxes))
    return root


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXSAL_CACHE", str(tmp_path / "cache"))


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("jaxsal: error:") and "Traceback" not in err[0], err[0]
    for n in needles:
        assert n in err[0], err[0]


def _run(argv) -> int:
    """``main``'s exit status, also when argparse exits (bad flag values)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _sweep_results(path, rows, mode="color"):
    configurations = [{"rank": i + 1, "config": i, "id": f"id{i}", **r, "mean_auc": 0.5 - 0.1 * i,
                       "mean_precision_20": 0.4, "auc:Tiny": 0.5} for i, r in enumerate(rows)]
    path.write_text(json.dumps({"mode": mode, "particles": 16, "best": configurations[0],
                                "configurations": configurations}))
    return path


@pytest.mark.parametrize("argv, needles", [
    (["--param", "lam"], ["--param", "NAME=VALUE"]),
    (["--param", "lamda=3"], ["--param lamda", "did you mean 'lam'"]),
    (["--param", "n_particles=3"], ["--param n_particles", "--particles"]),
    (["--param", "lam=abc"], ["--param lam", "not a number"]),
    (["--param", "lam=nan"], ["--param lam", "NaN"]),
    (["--param", "lam=inf"], ["--param lam", "inf"]),
    (["--param", "velocity=2"], ["--param velocity", "above its maximum 1"]),
    (["--param", "sigma_pos=-1"], ["--param sigma_pos", "below its minimum"]),
    (["--param", "w_color=0", "--param", "w_intensity=0", "--param", "w_motion=0"], ["--param", "all 0"]),
    (["--rank", "2"], ["--rank needs --params"]),
    (["--rank", "0"], ["--rank must be >= 1"]),
])
@pytest.mark.parametrize("command", ["track", "eval"])
def test_bad_param_values_are_one_line_errors(data, tmp_path, capsys, command, argv, needles):
    target = str(data / "Tiny") if command == "track" else str(data)
    assert _run([command, target, *argv, *(["--results", str(tmp_path / "r")] if command == "eval" else [])]) == 2
    _one_line_error(capsys, *needles)
    assert not (tmp_path / "r").exists()  # failed before any work


def test_bad_param_files(data, tmp_path, capsys):
    track = ["track", str(data / "Tiny"), "--params"]
    cases = []
    (tmp_path / "axis.toml").write_text("[params]\nlam = [10, 20]\n")
    cases.append(("axis.toml", [], ["[params] lam is a list or range"]))
    (tmp_path / "nan.toml").write_text("[params]\nlam = nan\n")
    cases.append(("nan.toml", [], ["nan.toml", "lam is NaN"]))
    (tmp_path / "typo.toml").write_text("[params]\nlamda = 3\n")
    cases.append(("typo.toml", [], ["typo.toml", "lamda", "did you mean 'lam'"]))
    (tmp_path / "str.toml").write_text('[params]\nlam = "x"\n')
    cases.append(("str.toml", [], ["str.toml", "lam", "must be a number"]))
    (tmp_path / "one.toml").write_text("[params]\nlam = 3\n")
    cases.append(("one.toml", ["--rank", "2"], ["--rank 2", "TOML"]))
    (tmp_path / "bad.json").write_text("{not json")
    cases.append(("bad.json", [], ["bad.json:1:2", "invalid JSON"]))
    (tmp_path / "other.json").write_text('{"a": 1}')
    cases.append(("other.json", [], ["other.json", "configurations"]))
    _sweep_results(tmp_path / "results.json", [{"lam": 20.0}, {"lam": 30.0}])
    cases.append(("results.json", ["--rank", "3"], ["--rank 3", "has 2 configurations"]))
    _sweep_results(tmp_path / "range.json", [{"velocity": 3.0}])
    cases.append(("range.json", [], ["range.json", "velocity = 3 is above its maximum 1"]))
    cases.append(("missing.json", [], ["missing.json: file not found"]))
    for name, extra, needles in cases:
        assert _run([*track, str(tmp_path / name), *extra]) == 2, name
        _one_line_error(capsys, "--params" if name != "one.toml" and "--rank" not in extra else "--rank", *needles)


def test_load_param_file_sources(tmp_path):
    from jaxsal.cli.common import load_param_file

    (tmp_path / "p.toml").write_text("[sweep]\nmode = 'color'\n[params]\nlam = 12\nsigma_pos = 0.2\n")
    assert load_param_file(tmp_path / "p.toml")[0] == {"lam": 12.0, "sigma_pos": 0.2}
    path = _sweep_results(tmp_path / "results.json", [{"lam": 20.0, "gamma_unused": 1.0}, {"lam": 30.0}])
    values, origin = load_param_file(path)
    assert values == {"lam": 20.0} and origin["rank"] == 1 and origin["mode"] == "color"
    assert load_param_file(path, 2)[0] == {"lam": 30.0}
    tune = tmp_path / "tune.json"
    tune.write_text(json.dumps({"mode": "fused", "ranked": [{"mean_auc": 0.4, "params": {"lam": 9.0, "velocity": 0.5}}]}))
    assert load_param_file(tune) == ({"lam": 9.0, "velocity": 0.5},
                                     {"file": str(tune), "kind": "tune", "rank": 1, "mean_auc": 0.4, "mode": "fused"})


def test_track_and_eval_record_the_parameters(data, tmp_path, capsys):
    (tmp_path / "sweep").mkdir()
    results = _sweep_results(tmp_path / "sweep" / "results.json", [{"lam": 21.0, "velocity": 0.3}, {"lam": 31.0}])
    out = tmp_path / "boxes.txt"
    argv = ["--mode", "color", "--particles", "16", "--params", str(results), "--rank", "2", "--param", "sigma_pos=0.15"]
    assert main(["track", str(data / "Tiny"), *argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "params: lam=31 sigma_pos=0.15" in printed
    rec = json.loads((tmp_path / "boxes.params.json").read_text())
    assert rec["mode"] == "color" and rec["particles"] == 16 and rec["seed"] == 0
    assert rec["overrides"] == {"lam": 31.0, "sigma_pos": 0.15}
    assert rec["sources"] == {"lam": str(results), "sigma_pos": "--param"}
    assert rec["from_file"]["rank"] == 2
    assert rec["params"]["lam"] == 31.0 and rec["params"]["sigma_pos"] == pytest.approx(0.15)
    assert len(out.read_text().splitlines()) == 4

    res = tmp_path / "res"
    assert main(["eval", str(data), *argv, "--results", str(res)]) == 0
    report = json.loads((res / "report.json").read_text())
    tr = report["trackers"]["jaxsal-color"]["params"]
    assert tr["overrides"] == {"lam": 31.0, "sigma_pos": 0.15} and tr["params"]["lam"] == 31.0
    # the same tracker, the same key, the same parameters: eval's boxes are track's
    assert (res / "jaxsal-color" / "Tiny.txt").read_text() == out.read_text()


def test_mode_mismatch_is_noted(data, tmp_path, capsys):
    from argparse import Namespace

    from jaxsal.cli.common import chosen_params

    results = _sweep_results(tmp_path / "results.json", [{"lam": 20.0}], mode="full")
    chosen = chosen_params(Namespace(mode="color", params=str(results), rank=None, param=[]))
    assert chosen.values == {"lam": 20.0}
    assert "searched with mode full" in capsys.readouterr().err
