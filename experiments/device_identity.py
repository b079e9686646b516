"""Does a sweep's result depend on the number of devices? (GitHub issue 11, "the same result on any number of devices")

The issue's check, as a new user would run it: ``jaxsal sweep`` of
``examples/sweep.toml`` (its ``sequences`` line removed: every sequence of the
folder) on Couple and Crossing cut to their first 40 frames, once on one CPU
device and once with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``,
each a fresh ``jaxsal`` process; then every (configuration, sequence) result
file is compared byte for byte and the AUCs number by number.

    python experiments/device_identity.py [--data ../shared/data/otb] [--frames 40] [--work DIR]

Prints the comparison; writes nothing into the repository (its sweeps go to
``--work``, default a temporary folder). Before the fix of 248c465 it printed
"24 result files differ; largest AUC difference 0.027381"; after it, "0 result
files differ; largest AUC difference 0".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SEQUENCES = ("Couple", "Crossing")


def cut(data: Path, out: Path, frames: int) -> None:
    """OTB-layout copies (symlinked images) of SEQUENCES with their first ``frames`` frames."""
    for name in SEQUENCES:
        src = data / name
        imgs = sorted((src / "img").iterdir())[:frames]
        (out / name / "img").mkdir(parents=True, exist_ok=True)
        for p in imgs:
            link = out / name / "img" / p.name
            if not link.exists():
                link.symlink_to(p.resolve())
        gt = (src / "groundtruth_rect.txt").read_text().splitlines()[:frames]
        (out / name / "groundtruth_rect.txt").write_text("\n".join(gt) + "\n")


def sweep(dataset: Path, grid: Path, out: Path, devices: int) -> None:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if devices > 1:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    cmd = [sys.executable, "-c", "import sys; from jaxsal.cli import main; sys.exit(main(sys.argv[1:]))",
           "sweep", str(dataset), "--grid", str(grid), "--out", str(out)]
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)


def results(out: Path) -> dict[tuple[str, str], tuple[bytes, float]]:
    res = {}
    for f in sorted((out / "runs").rglob("*.json")):
        raw = f.read_bytes()
        rec = json.loads(raw)
        res[(rec["sequence"], rec["config"])] = (raw, rec["auc"])
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "otb")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--devices", type=int, default=4)
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="jaxsal-device-identity-"))
    dataset = work / "data"
    cut(args.data, dataset, args.frames)
    grid = work / "sweep.toml"
    grid.write_text("".join(line for line in (ROOT / "examples" / "sweep.toml").read_text().splitlines(True)
                            if not line.startswith("sequences")))
    runs = {}
    for n in (1, args.devices):
        sweep(dataset, grid, work / f"devices{n}", n)
        runs[n] = results(work / f"devices{n}")
    one, many = runs[1], runs[args.devices]
    if set(one) != set(many):
        raise SystemExit(f"the two sweeps hold different results: {sorted(set(one) ^ set(many))}")
    apart = [k for k in one if one[k][0] != many[k][0]]
    worst = max(abs(one[k][1] - many[k][1]) for k in one)
    print(f"{len(one)} (configuration, sequence) results of {', '.join(SEQUENCES)} ({args.frames} frames each), "
          f"1 vs {args.devices} devices: {len(apart)} result files differ; largest AUC difference {worst:.6g}")
    print(f"sweeps in {work}")


if __name__ == "__main__":
    main()
