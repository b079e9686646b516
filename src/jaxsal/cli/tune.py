"""``jaxsal tune``: gradient search of tracker parameters on a dataset, cross-validated, resumable, distributed.

``jaxsal tune DATASET --params lam,sigma_pos`` descends the smooth tracking
loss (:mod:`jaxsal.tune.loss`) with optax from ``--starts`` starting points at
once (the preset's values and perturbations of them), scores the iterates by
the true OTB AUC and keeps the best (:func:`jaxsal.tune.search`). With
``--folds K`` every fold of ``jaxsal sweep --folds K`` (the same folds for
the same ``--fold-seed``) gets its own search on the other folds, scored on
itself; then a search on every sequence gives the setting to use. Results:
``OUT/results.csv`` / ``results.json`` in the sweep's format (one row per
scored iterate of the all-data search, best first; ``jaxsal track --params
OUT/results.json`` uses the best), per-(iterate, sequence) records under
``OUT/runs`` and each search's state under ``OUT/tune`` (a rerun resumes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxsal.cli.common import CLIError, host_port, int_at_least, nonneg_int, positive_int, select, start_distributed, writable

__all__ = ["add_parsers", "COMMANDS"]


def _positive_float(flag):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
        if not v > 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{flag} must be a positive number, got {text}")
        return v

    return parse


def _names(text):
    names = [n.strip() for n in text.split(",")]
    if not text.strip() or any(not n for n in names):
        raise argparse.ArgumentTypeError(f"--params must be comma-separated TrackerParams fields, got {text!r}")
    return names


def add_parsers(sub) -> None:
    from jaxsal.presets import PRESETS

    t = sub.add_parser("tune", help="gradient search of tracker parameters on a dataset folder (optax through the tracker)")
    t.add_argument("dataset", help="folder of sequences (OTB layout)")
    t.add_argument("--params", type=_names, required=True, metavar="NAMES",
                   help="comma-separated TrackerParams fields to tune, e.g. lam,sigma_pos,lam_ring")
    t.add_argument("--mode", choices=tuple(PRESETS), default="color", help="tracker preset (default color)")
    t.add_argument("--particles", type=positive_int("--particles"), default=64, help="particle count N (default 64)")
    t.add_argument("--seed", type=nonneg_int("--seed"), default=0, help="the tracker's random seed (default 0)")
    t.add_argument("--starts", type=positive_int("--starts"), default=4, help="starting points searched at once (default 4)")
    t.add_argument("--screen", type=positive_int("--screen"), metavar="K",
                   help="score K starting points first (the preset's values and K-1 perturbations, by true AUC) and "
                        "descend from the best --starts of them (default: descend from every start)")
    t.add_argument("--start-seed", type=nonneg_int("--start-seed"), default=0, help="seed of the starting points (default 0)")
    t.add_argument("--spread", type=_positive_float("--spread"), default=0.5,
                   help="std of the starts around the preset's values, in unconstrained units (default 0.5)")
    # A literal: the parsers build without importing JAX; tests/test_tune_cli.py checks it is config.HISTOGRAM_GRADIENTS.
    t.add_argument("--histogram-gradient", choices=("none", "bilinear"), default="none",
                   help="the box histograms' derivative in the boxes: none (default: floor reads, 0) or bilinear "
                        "(that of bilinear reads, so the position parameters also see how moving a particle changes "
                        "its weight; ~4x the cost, and no better held out in experiments/results/tune.md); the "
                        "tracker's boxes are the same either way")
    t.add_argument("--steps", type=nonneg_int("--steps"), default=8, help="optimiser steps per search (default 8)")
    t.add_argument("--lr", type=_positive_float("--lr"), default=0.05, help="Adam's learning rate, unconstrained units (default 0.05)")
    t.add_argument("--batch-sequences", type=positive_int("--batch-sequences"), metavar="M",
                   help="sequences per step (default: all of them)")
    t.add_argument("--eval-every", type=positive_int("--eval-every"), default=1, metavar="E",
                   help="score the iterates by true AUC every E steps (default 1)")
    t.add_argument("--sequences", nargs="+", help="only these targets (names as listed)")
    t.add_argument("--max-frames", type=int_at_least("--max-frames", 2), metavar="T", help="use only the first T frames of each target")
    t.add_argument("--folds", type=int_at_least("--folds", 2), metavar="K",
                   help="cross-validate: K folds of sequences as in 'jaxsal sweep --folds K' (one search per fold)")
    t.add_argument("--fold-seed", type=nonneg_int("--fold-seed"), default=0, help="seed of the fold shuffle (default 0)")
    t.add_argument("--out", default="tune", help="results folder (default ./tune); a rerun resumes what is there")
    t.add_argument("--batch", type=positive_int("--batch"), help="configurations per device per compiled call when scoring")
    t.add_argument("--top", type=positive_int("--top"), default=5, help="print the best K iterates (default 5)")
    t.add_argument("--distributed", action="store_true",
                   help="join a multi-process JAX job (jax.distributed.initialize; SLURM and other clusters are detected)")
    t.add_argument("--coordinator", type=host_port, metavar="HOST:PORT", help="with --distributed: process 0's address")
    t.add_argument("--num-processes", type=positive_int("--num-processes"), help="with --distributed: the number of processes")
    t.add_argument("--process-id", type=nonneg_int("--process-id"), help="with --distributed: this process's id")


def _table(res, config):
    """The sweep's table of a search's scored iterates, with where each came from."""
    import numpy as np

    from jaxsal import sweep

    its = res.iterates
    stack = lambda m: np.stack([getattr(it, m) for it in its])  # noqa: E731
    table_src = sweep.SweepResult(res.sequences, stack("auc"), stack("precision_20"), stack("success_50"),
                                  [it.id for it in its], None, res.stats)
    rows = sweep.table(table_src, [it.values for it in its])
    for r in rows:
        it = its[r["config"]]
        r.update(step=it.step, start=it.start, loss=it.loss, scored_by=it.source)
    return rows


def cmd_tune(args) -> int:
    import jax
    from tqdm import tqdm

    from jaxsal import datasets, sweep, tune
    from jaxsal.cli.common import enable_compile_cache
    from jaxsal.presets import preset

    enable_compile_cache(every=True)  # a search runs the same programs on every rerun
    try:
        config, base = preset(args.mode, n_particles=args.particles, histogram_gradient=args.histogram_gradient)
    except ValueError as exc:
        raise CLIError(f"--particles {args.particles} with --mode {args.mode}: {exc}") from None
    try:
        names = tune.check_names(config, args.params)  # unknown / static / unreachable names fail before any work
    except tune.TuneError as exc:
        raise CLIError(f"--params: {exc} (--mode {args.mode})") from None
    out = Path(args.out)
    writable("--out", out)
    seqs = select(datasets.list_sequences(args.dataset), args.sequences, "--sequences", args.dataset)
    seqs = [tune.first_frames(s, args.max_frames) for s in seqs]
    unscored = [s.name for s in seqs if s.groundtruth is None]
    if unscored:
        raise CLIError(f"{args.dataset}: {', '.join(unscored[:3])} has no ground truth to tune on")
    if args.folds is not None and args.folds > len(seqs):
        raise CLIError(f"--folds {args.folds}: only {len(seqs)} sequences")
    n_train = len(seqs) - (-(-len(seqs) // args.folds) if args.folds else 0)
    if args.batch_sequences is not None and args.batch_sequences > n_train:
        raise CLIError(f"--batch-sequences {args.batch_sequences}: a search has only {n_train} sequences")
    if args.screen is not None and args.screen < args.starts:
        raise CLIError(f"--screen {args.screen}: must be at least --starts ({args.starts})")
    start_distributed(args)
    lead = jax.process_index() == 0
    say = print if lead else (lambda *a, **k: None)
    key = jax.random.key(args.seed)
    starts = tune.random_starts(args.start_seed, base, names, args.screen or args.starts, spread=args.spread)
    mesh = sweep.config_mesh()
    kwargs = dict(steps=args.steps, learning_rate=args.lr, batch_sequences=args.batch_sequences, eval_every=args.eval_every,
                  screen_top=None if args.screen is None else args.starts,
                  mesh=mesh, **({} if args.batch is None else {"block": args.batch}))
    say(f"tune: {', '.join(names)} from {args.starts} starts"
        f"{f' (the best of {args.screen})' if args.screen else ''}, {args.steps} steps, {len(seqs)} sequences"
        f"{f', {args.folds} folds' if args.folds else ''}, mode {args.mode}, N={args.particles}, "
        f"{mesh.devices.size} device(s) in {jax.process_count()} process(es)")
    bar = tqdm(total=None, desc="tune", unit="frame", unit_scale=True, file=sys.stderr, disable=None if lead else True)
    kwargs["progress"] = bar.update
    if args.folds:
        res = tune.cross_validate_search(key, config, base, names, seqs, starts, k=args.folds, fold_seed=args.fold_seed,
                                         out=out, **kwargs)
        final, stopped, cost = res.final, res.stopped, res.cost
    else:
        final = tune.search(key, config, base, names, seqs, starts, store=out, checkpoint=out / "tune" / "all.json", **kwargs)
        res, stopped, cost = None, final.stopped, final.cost
    bar.close()
    rows = _table(final, config) if final.iterates else []
    st = final.stats
    extra = {
        "command": "tune", "dataset": str(args.dataset), "mode": args.mode, "particles": args.particles,
        "tracker_seed": args.seed, "swept": list(names), "starts": starts.tolist(), "start_seed": args.start_seed,
        "screen": args.screen, "screened": final.screened,
        "spread": args.spread, "steps": args.steps, "learning_rate": args.lr, "histogram_gradient": args.histogram_gradient,
        "batch_sequences": args.batch_sequences,
        "eval_every": args.eval_every, "max_frames": args.max_frames, "sequences": final.sequences,
        "devices": int(mesh.devices.size), "processes": jax.process_count(), "stats": st.as_dict(),
        "cost": {"gradient_frames": cost.gradient_frames, "forward_frames": cost.forward_frames},
        "stopped": stopped, "losses": final.losses.tolist(),
    }
    if res is not None:
        extra["cross_validation"] = {
            "metric": "auc", "folds": args.folds, "fold_seed": args.fold_seed, **res.cv.as_dict(),
            "chosen_params": [s.iterates[i].values if s.iterates else None for s, i in zip(res.searches, res.cv.chosen)],
            "final_params": final.best_values() if final.iterates else None,
            "fold_searches": [{"sequences": s.sequences, "steps_done": s.steps_done, "stopped": s.stopped,
                               "best": s.iterates[s.best].values if s.iterates else None, "screened": s.screened,
                               "best_train_auc": s.iterates[s.best].mean_auc if s.iterates else None} for s in res.searches],
        }
    if lead:
        csv_path, json_path = sweep.write_tables(out, rows, extra)
    say(f"\n{'rank':>4} {'step':>4} {'start':>5} {'AUC':>6} {'P@20':>6}  parameters")
    for r in rows[: args.top]:
        say(f"{r['rank']:>4} {r['step']:>4} {r['start']:>5} {r['mean_auc']:6.3f} {r['mean_precision_20']:6.3f}  "
            + " ".join(f"{n}={r[n]:.6g}" for n in names))
    if rows:
        first = next(r for r in rows if r["step"] == (-1 if args.screen else 0) and r["start"] == 0)  # row 0: the preset
        say(f"\nbest: step {rows[0]['step']} of start {rows[0]['start']} ({rows[0]['mean_auc']:.3f} AUC; "
            f"the preset's values: {first['mean_auc']:.3f})")
    if res is not None:
        say(f"cross-validated AUC ({args.folds} folds, seed {args.fold_seed}): {res.cv.score:.3f} "
            f"(all-data best {res.cv.final_score:.3f})")
    say(f"cost: {cost.gradient_frames} frames forward+backward, {cost.forward_frames} forward (scoring); "
        f"compile {st.compile_seconds:.1f}s ({st.programs} programs), run {st.run_seconds:.1f}s")
    if lead:
        say(f"results: {csv_path}, {json_path}")
    if stopped:
        raise CLIError(f"{stopped} (in {out / 'results.csv'})")
    return 0


COMMANDS = {"tune": cmd_tune}
