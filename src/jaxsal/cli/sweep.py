"""``jaxsal sweep``: grid or random search over a dataset, cross-validated, resumable, distributed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxsal.cli.common import CLIError, config_params, host_port, int_at_least, nonneg_int, positive_int, select, start_distributed, writable

__all__ = ["add_parsers", "COMMANDS"]


def add_parsers(sub) -> None:
    w = sub.add_parser("sweep", help="evaluate many tracker configurations (grid or random search) on a dataset folder")
    w.add_argument("dataset", help="folder of sequences (OTB layout)")
    w.add_argument("--grid", required=True, metavar="FILE", help="sweep file (TOML; see examples/sweep.toml)")
    w.add_argument("--random", type=positive_int("--random"), metavar="K", help="sample K configurations instead of the grid")
    w.add_argument("--seed", type=nonneg_int("--seed"), default=0, help="seed of --random (the tracker's is tracker_seed in the file)")
    w.add_argument("--out", default="sweep", help="results folder (default ./sweep); a rerun skips what is done there")
    w.add_argument("--batch", type=positive_int("--batch"), help="configurations per device per compiled call (default: the file's batch)")
    w.add_argument("--top", type=positive_int("--top"), default=5, help="print the best K configurations (default 5)")
    w.add_argument("--per-frame", action="store_true", help="also store per-frame IoU of every (configuration, sequence)")
    w.add_argument("--folds", type=int_at_least("--folds", 2), metavar="K",
                   help="cross-validate: K folds of sequences (K = number of sequences: leave one out); "
                        "each fold's best on the other folds is scored on it")
    w.add_argument("--fold-seed", type=nonneg_int("--fold-seed"), default=0, help="seed of the fold shuffle (default 0)")
    w.add_argument("--plot", metavar="DIR", help="write the mean metric against each swept parameter here; needs matplotlib")
    w.add_argument("--distributed", action="store_true",
                   help="join a multi-process JAX job (jax.distributed.initialize; SLURM and other clusters are detected)")
    w.add_argument("--coordinator", type=host_port, metavar="HOST:PORT",
                   help="with --distributed: process 0's address (default: detected, or $JAX_COORDINATOR_ADDRESS)")
    w.add_argument("--num-processes", type=positive_int("--num-processes"), help="with --distributed: the number of processes")
    w.add_argument("--process-id", type=nonneg_int("--process-id"), help="with --distributed: this process's id")


def _cpu_devices(n_configs: int, batch: int) -> None:
    """As the console script, before JAX starts: one CPU device per core, but no more than the sweep's
    compiled calls of ``batch`` settings fill (``ceil(n_configs / batch)``). Every device runs fixed blocks
    of ``batch`` settings, so the boxes are the same on any device count, but a device without a block of
    its own would only compute padding (copies of a setting). A caller's ``XLA_FLAGS`` count stays."""
    from jaxsal import xla_flags

    xla_flags.host_devices(count=max(1, min(xla_flags.host_device_count(), -(-n_configs // batch))))


def cmd_sweep(args) -> int:
    import jax
    from tqdm import tqdm

    from jaxsal import datasets, sweep, sweepfile
    from jaxsal import params as params_mod

    spec = sweepfile.load_sweep(args.grid)  # a bad file fails before JAX starts
    if args.random is not None and args.random > sweepfile.MAX_CONFIGURATIONS:
        raise CLIError(f"--random: at most {sweepfile.MAX_CONFIGURATIONS} configurations, got {args.random}")
    configs = sweepfile.configurations(spec, args.random, args.seed)
    valid, bad = sweepfile.split_valid(configs)
    batch = args.batch or spec.batch
    if getattr(args, "console", False) and not args.distributed:
        _cpu_devices(len(valid), batch)
    if args.plot:
        from jaxsal.plots import PlotUnavailable, pyplot

        try:
            pyplot()
        except PlotUnavailable as exc:
            raise CLIError(f"--plot: {exc}") from None
    for flag, folder in (("--out", args.out), ("--plot", args.plot)):
        if folder:
            writable(flag, Path(folder))  # fail before the work, not after it
    seqs = select(datasets.list_sequences(args.dataset), spec.sequences, f"{args.grid}: [sweep] sequences", args.dataset)
    if args.folds is not None and args.folds > len(seqs):
        raise CLIError(f"--folds {args.folds}: only {len(seqs)} sequences")
    start_distributed(args)
    lead = jax.process_index() == 0
    say = print if lead else (lambda *a, **k: None)
    for _, _, reason in bad:
        say(f"jaxsal: skipped {reason}", file=sys.stderr)
    if not valid:
        raise CLIError(f"{args.grid}: every configuration is invalid ({len(bad)} skipped)")
    rows = [c for _, c in valid]
    config, base = config_params(argparse.Namespace(mode=spec.mode, particles=spec.particles))
    key = jax.random.key(spec.tracker_seed)
    params = params_mod.stack_params(rows, base)
    mesh = sweep.config_mesh()
    out = Path(args.out)
    say(f"sweep: {len(rows)} configurations x {len(seqs)} sequences, mode {spec.mode}, N={spec.particles}, "
        f"batch {batch}, {mesh.devices.size} device(s) in {jax.process_count()} process(es)")
    bar = tqdm(total=0, desc="sweep", unit="cfg-frame", unit_scale=True, file=sys.stderr, disable=None if lead else True)

    def plan(todo, done):
        bar.total = todo
        bar.refresh()
        if done:
            say(f"resuming: {done} configuration-frames already in {out}/runs", file=sys.stderr)

    res = sweep.evaluate_params(key, config, params, seqs, mesh=mesh, block=batch, per_frame=args.per_frame,
                                store=out, progress=bar.update, on_sequence=lambda n: bar.set_postfix_str(n), on_plan=plan)
    bar.close()
    if res.stats.duplicates:
        say(f"jaxsal: {res.stats.duplicates} configurations repeat an earlier one; each ran once", file=sys.stderr)
    table = sweep.table(res, rows, metric=spec.metric)
    for r in table:  # rows carry the file's configuration index, not the valid-list position
        r["config"] = valid[r["config"]][0]
    st = res.stats
    extra = {
        "dataset": str(args.dataset), "sweep_file": str(args.grid), "mode": spec.mode, "particles": spec.particles,
        "tracker_seed": spec.tracker_seed, "random": args.random, "seed": args.seed, "metric": spec.metric,
        "swept": list(spec.swept), "sequences": res.sequences, "devices": int(mesh.devices.size),
        "processes": jax.process_count(), "stats": st.as_dict(),
        "skipped": [{"config": i, "params": c, "reason": why} for i, c, why in bad],
    }
    cv = None
    if args.folds is not None:
        cv = sweep.cross_validate(getattr(res, spec.metric), res.sequences, k=args.folds, seed=args.fold_seed)
        file_index = lambda p: valid[p][0]
        extra["cross_validation"] = {
            "metric": spec.metric, "folds": args.folds, "fold_seed": args.fold_seed, **cv.as_dict(),
            "chosen": [file_index(p) for p in cv.chosen], "final": file_index(cv.final),
            "chosen_params": [rows[p] for p in cv.chosen], "final_params": rows[cv.final],
        }
    if lead:
        csv_path, json_path = sweep.write_tables(out, table, extra)
    m = f"mean_{spec.metric}"
    say(f"\n{'rank':>4} {'config':>6} {'AUC':>6} {'P@20':>6}  parameters")
    for r in table[: args.top]:
        say(f"{r['rank']:>4} {r['config']:>6} {r['mean_auc']:6.3f} {r['mean_precision_20']:6.3f}  "
            f"{sweepfile.describe({k: r[k] for k in spec.order})}")
    say(f"\nbest by {m}: config {table[0]['config']} ({table[0][m]:.3f})")
    if cv is not None:
        say(f"cross-validated {spec.metric} ({args.folds} folds, seed {args.fold_seed}): {cv.score:.3f} "
            f"(all-data best {cv.final_score:.3f}); chosen per fold: {', '.join(str(valid[p][0]) for p in cv.chosen)}")
    say(f"compile {st.compile_seconds:.1f}s ({st.programs} programs, {st.cache_hits} from the persistent cache), "
        f"run {st.run_seconds:.1f}s ({st.config_frames} configuration-frames"
        f"{f', {st.config_frames / st.run_seconds:.0f}/s' if st.config_frames and st.run_seconds > 0 else ''})")
    if lead:
        if args.plot:
            from jaxsal.plots import sweep_plots

            written = sweep_plots(table, list(spec.swept), args.plot, metric=spec.metric)
            say(f"plots: {len(written)} PNG files in {args.plot}")
        say(f"results: {csv_path}, {json_path}")
    return 0


COMMANDS = {"sweep": cmd_sweep}
