"""Choose every preset's parameters by cross-validation over sequences (issue 12).

Two stages. Stage 1 searches preset ``color``'s ten knobs (motion model, model
updates, resampling, the lost gate); its choice is every preset's base (every
fold chose the same setting, so no held-out sequence leaks into a later
stage's folds through that base). Stage 2 searches, for each other mode, only
that mode's own cue knobs on the base. For each mode, ``jaxsal sweep`` runs a
seeded random search of its sweep file
(``experiments/sweeps/select_<mode>.toml``) on every target of
``../shared/data/otb`` and cross-validates it with 5 folds of sequences
(``--folds 5``): each fold's best setting on the other four folds is scored on
it. The cross-validated AUC (each target scored by a setting chosen without
it) is the estimate of what the mode gives on footage it was not tuned on;
the final setting (best on all targets) becomes the preset's parameters in
``jaxsal/presets.py``, by hand, with this file's record as the reason. The
all-data score of that setting is optimistic and is reported beside the
cross-validated one, never instead.

    python experiments/cross_validate.py [--modes color full] [--configs K]

runs (or resumes: results are stored per (setting, sequence) under
``experiments/results/select/<mode>/runs``; only results.json and results.csv
are committed) and writes ``experiments/results/select.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "otb"
OUT = HERE / "results" / "select"
MODES = ("color", "saliency", "fused", "asvm", "full", "paper")
CONFIGS = {"color": 40, "full": 16}  # random settings per mode; 6 for the others (their spaces have 4-5 knobs)


def run(mode: str, configs: int, seed: int, folds: int, data: Path) -> dict:
    out = OUT / mode
    cmd = [sys.executable, "-m", "jaxsal.cli", "sweep", str(data), "--grid", str(HERE / "sweeps" / f"select_{mode}.toml"),
           "--random", str(configs), "--seed", str(seed), "--folds", str(folds), "--out", str(out), "--top", "3"]
    print(" ".join(cmd), flush=True)
    t0 = time.time()
    subprocess.run(cmd, check=True, cwd=ROOT)
    res = json.loads((out / "results.json").read_text())
    res["wall_seconds"] = time.time() - t0
    return res


def render(results: dict) -> str:
    lines = ["# Parameter selection by cross-validation over sequences", "",
             "`python experiments/cross_validate.py`: per mode a seeded random search of `experiments/sweeps/select_<mode>.toml` "
             "(`jaxsal sweep --random K --seed S --folds 5`) on every target; *CV AUC*: each target scored by the setting "
             "chosen on the other folds (the estimate for new footage); *all-data AUC*: the final setting, best on all "
             "targets (optimistic). The final setting is the preset's parameters (`jaxsal/presets.py`).", "",
             "| mode | settings | CV AUC | all-data AUC of the final setting | chosen per fold (setting index) | load avg |",
             "|---|---|---|---|---|---|"]
    for mode, r in results.items():
        cv = r["cross_validation"]
        lines.append(f"| {mode} | {len(r['configurations'])} | {cv['score']:.3f} | {cv['final_score']:.3f} | "
                     f"{', '.join(map(str, cv['chosen']))} | {r.get('load_avg', '-')} |")
    lines += ["", "## Final settings", ""]
    for mode, r in results.items():
        fp = r["cross_validation"]["final_params"]
        lines.append(f"- **{mode}** (setting {r['cross_validation']['final']}): " + ", ".join(f"{k}={v:.4g}" for k, v in fp.items()))
    lines += ["", "## Folds", ""]
    for mode, r in results.items():
        cv = r["cross_validation"]
        parts = [f"{{{', '.join(f)}}}: train {tr:.3f}, held out {ho:.3f}" for f, tr, ho in zip(cv["folds"], cv["train"], cv["held_out"])]
        lines.append(f"- **{mode}**: " + "; ".join(parts))
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--configs", type=int, default=None, help="random settings per mode (default: 40 colour, 16 full, 6 others)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random search")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--data", type=Path, default=DATA)
    args = ap.parse_args(argv)
    record = OUT / "summary.json"
    results = json.loads(record.read_text()) if record.is_file() else {}
    for mode in args.modes:
        load = os.getloadavg()[0]
        results[mode] = run(mode, args.configs or CONFIGS.get(mode, 6), args.seed, args.folds, args.data)
        results[mode]["load_avg"] = round(load, 1)
        if record.is_file():  # another run may have finished other modes meanwhile
            results = {**json.loads(record.read_text()), **{m: r for m, r in results.items() if m in args.modes}}
        keep = {m: {k: v for k, v in r.items() if k in ("cross_validation", "configurations", "stats", "wall_seconds", "load_avg")}
                for m, r in results.items()}
        record.write_text(json.dumps(keep, indent=1))
    (HERE / "results" / "select.md").write_text(render({m: results[m] for m in MODES if m in results}))
    print((HERE / "results" / "select.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
