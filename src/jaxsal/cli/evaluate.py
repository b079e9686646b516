"""``jaxsal eval``: every target of a dataset, OTB one-pass scores, results in the toolkit layout."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from jaxsal.cli.common import CLIError, add_param_options, chosen_params, config_params, nonneg_int, params_record, positive_int, select

__all__ = ["add_parsers", "COMMANDS"]


def add_parsers(sub) -> None:
    from jaxsal.presets import PRESETS

    e = sub.add_parser("eval", help="track every target of a dataset folder and score it (OTB one-pass)")
    e.add_argument("dataset", help="folder of sequences (OTB layout)")
    e.add_argument("--mode", choices=tuple(PRESETS), nargs="+", default=["full"], help="presets to evaluate (default full)")
    e.add_argument("--results", default="results", help="results folder (default ./results)")
    e.add_argument("--particles", type=positive_int("--particles"), default=256)
    e.add_argument("--seed", type=nonneg_int("--seed"), default=0)
    e.add_argument("--sequences", nargs="+", help="only these targets (names as listed)")
    e.add_argument("--plot", metavar="DIR", help="write OTB-style success / precision plots (overall and per attribute) here; needs matplotlib")
    add_param_options(e)


def cmd_eval(args) -> int:
    import jax
    from tqdm import tqdm

    from jaxsal import datasets, metrics
    from jaxsal.runner import run_sequence

    chosen = chosen_params(args)  # a bad --param / --params fails before any work
    for mode in args.mode:
        config_params(args, mode, chosen=chosen)
    seqs = select(datasets.list_sequences(args.dataset), args.sequences, "--sequences", args.dataset)
    unscored = [s.name for s in seqs if s.groundtruth is None]
    if unscored:
        raise CLIError(f"{args.dataset}: only the first frame is annotated in {', '.join(unscored[:3])}"
                       f"{' ...' if len(unscored) > 3 else ''} (GOT-10k's test split withholds the rest): "
                       "nothing to score; track them with 'jaxsal track' and submit the boxes to the benchmark's server")
    if args.plot:
        from jaxsal.plots import PlotUnavailable, pyplot

        try:
            pyplot()  # fail before the work, not after it
        except PlotUnavailable as exc:
            raise CLIError(f"--plot: {exc}") from None
    results = Path(args.results)
    attrs = {s.name: list(s.attributes) for s in seqs}
    report = {"dataset": str(args.dataset), "particles": args.particles, "seed": args.seed, "trackers": {}}
    jobs = [(m, s) for m in args.mode for s in seqs]
    per = {m: {} for m in args.mode}
    bar = tqdm(jobs, desc="eval", unit="seq", file=sys.stderr, disable=None)
    for mode, seq in bar:
        bar.set_postfix_str(f"{mode} {seq.name}")
        config, params = config_params(args, mode, chosen=chosen)
        res = run_sequence(jax.random.key(args.seed), config, params, seq, seq.init_box)  # streamed from its files
        name = f"jaxsal-{mode}"
        metrics.write_results(results, name, seq.name, res.boxes, res.frame_times)
        ev = metrics.evaluate(res.boxes, seq.groundtruth, res.frame_times)
        ev["compile_seconds"] = res.compile_seconds
        ev["fps"] = res.fps
        per[mode][seq.name] = ev
    bar.close()
    for mode in args.mode:
        name = f"jaxsal-{mode}"
        summary = metrics.summarize(per[mode], attrs)
        _, params = config_params(args, mode, chosen=chosen)
        report["trackers"][name] = {"params": params_record(args, mode, params, chosen),
                                    "per_sequence": per[mode], "summary": summary}
        print(f"\n{name} (params: {chosen.describe()})")
        print(f"{'sequence':<28}{'AUC':>7}{'P@20':>7}{'FPS':>8}")
        for sname, ev in per[mode].items():
            print(f"{sname:<28}{ev['auc']:7.3f}{ev['precision_20']:7.3f}{ev['fps']:8.0f}")
        mean_fps = float(np.mean([ev["fps"] for ev in per[mode].values()]))
        print(f"{'mean':<28}{summary['mean']['auc']:7.3f}{summary['mean']['precision_20']:7.3f}{mean_fps:8.0f}")
    path = metrics.write_report(results / "report.json", report)
    if args.plot:
        from jaxsal.plots import otb_plots

        summaries = {name: t["summary"] for name, t in report["trackers"].items()}
        written = otb_plots({n: s["mean"] for n, s in summaries.items()}, args.plot)
        codes = sorted({c for s in summaries.values() for c in s["per_attribute"]})
        for c in codes:
            group = {n: s["per_attribute"][c] for n, s in summaries.items() if c in s["per_attribute"]}
            written += otb_plots(group, args.plot, title=c, prefix=f"{c}_")
        print(f"plots: {len(written)} PNG files in {args.plot}")
    print(f"\nresults: {results}/<tracker>/<seq>.txt; report: {path}")
    return 0


COMMANDS = {"eval": cmd_eval}
