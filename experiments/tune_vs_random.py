"""Gradient search (``jaxsal tune``) against random search (``jaxsal sweep --random``) at equal cost (issue 16).

Both search the same parameters of preset ``--mode`` (default ``color``) on the
same targets, with the same sequence folds (:func:`jaxsal.sweep.folds`,
``--folds`` K, fold seed 0), the same tracker key, and are scored the same way:
each fold's choice, made on the other folds, is scored by the OTB success AUC
on the held-out fold (the cross-validated AUC, mean over targets).

* **Random**: ``sweepfile.configurations(spec, P, seed)``, i.e. exactly the
  draws of ``jaxsal sweep --grid <file> --random P --seed seed`` with the
  ranges of ``experiments/sweeps/select_color.toml`` for the searched names,
  all scored on every target (:func:`jaxsal.sweep.evaluate_params`); at a
  budget of ``b`` forward frames per fold the search has seen the first
  ``floor(b / F_train)`` of them, and :func:`jaxsal.sweep.cross_validate`
  on those rows picks each fold's setting.
* **Gradient**: :func:`jaxsal.tune.cross_validate_search`, one search per fold
  on its training targets, ``--starts`` S starts (``configurations(spec, S,
  seed)``: random draws from the same ranges, so both start from the same
  kind of information), ``--steps`` K Adam
  steps, full batch; at a budget of ``b`` the fold's choice is its best iterate
  by true AUC among those scored within ``b``
  (:meth:`jaxsal.tune.SearchResult.best_until`).
* **Cost**, per fold, in forward tracker frames on the training targets: a
  forward-and-backward frame counts ``r`` forward frames, with ``r`` measured
  here first (median of 3 timed calls after the compiling one, one target,
  the S starts at once against the same S settings in one forward block). The
  budget ``B`` is the gradient search's whole cost; fractions 1/8, 1/4, 1/2, 1
  of it are reported. Held-out scoring is the same for both and not counted.

Three seeds (random draws and, through them, the starts); folds fixed.

    nice -n 15 /work/main/.venv/bin/python experiments/tune_vs_random.py

Writes experiments/results/NAME.{md,json} (``--name``, default ``tune_reduced``;
experiments/results/tune.md summarises the recorded runs); per-(setting, target)
results are kept under --work (default /tmp/jaxsal-tune-vs-random), so a rerun
resumes. ``--ratio-only`` measures just the cost of a gradient frame in forward
frames for both histogram gradients (tune_ratio.json).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
TARGETS = ("Couple", "Crossing", "Girl", "Jogging-1", "MotorRolling", "vot2015_bag")  # the dev targets (examples/sweep.toml)
NAMES = ("lam", "lam_ring", "sigma_pos", "sigma_scale", "sigma_aspect", "velocity", "update_rate")
FRACTIONS = (0.125, 0.25, 1 / 3, 0.5, 1.0)  # 1/3: the bar (runs before 2026-12-21 19:00 have the other four)
SCREEN_DRAWS = 4096  # with --screen: the one list of random draws both searches take theirs from (its first rows)


def _spec(mode: str, particles: int):
    """The random search's sweep file: select_color.toml's ranges of ``NAMES``."""
    from jaxsal import sweepfile

    full = sweepfile.load_sweep(HERE / "sweeps" / "select_color.toml")
    lines = ["[sweep]", f'mode = "{mode}"', f"particles = {particles}", "tracker_seed = 0", "[params]"]
    for n in NAMES:
        r = full.ranges[n]
        lines.append(f"{n} = {{ min = {r.min!r}, max = {r.max!r}, log = {str(r.log).lower()} }}")
    return sweepfile.parse_sweep("\n".join(lines) + "\n", "tune_vs_random"), "\n".join(lines[4:])


def _ratio(key, config, base, seq, frames, starts, settings, reps=3) -> dict:
    """Seconds per start-frame of the search's gradient program (``starts`` at once, features computed once and
    kept, as the search keeps them) over seconds per config-frame of the random search's forward sweep
    (``settings``: one block of :data:`jaxsal.sweep.DEFAULT_BLOCK`, frame features included)."""
    import jax
    import numpy as np

    from jaxsal import sweep
    from jaxsal.params import stack_params
    from jaxsal.tune import encode, loss

    rows = [dict(zip(NAMES, r.tolist())) for r in settings]
    params = stack_params(rows, base)
    progs = sweep.Programs()

    def timed(fn):
        fn()
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    fwd_t = timed(lambda: sweep.sweep_sequence(key, config, params, frames, seq.init_box, block=sweep.DEFAULT_BLOCK,
                                               programs=progs))
    fw = loss.build(config, frames.shape[1:3], NAMES)
    prob = loss.problem(frames, np.asarray(seq.groundtruth, np.float32))
    b32 = base.as_arrays()
    feats = jax.block_until_ready(jax.jit(fw.features)(b32, prob.frames))
    vg = jax.jit(fw.value_and_grad)
    u, kd = encode(NAMES, starts), jax.random.key_data(key)
    grad_t = timed(lambda: jax.block_until_ready(vg(u, kd, b32, feats, prob)))
    # The same program without the backward pass (vmapped over the starts, features kept): the intrinsic price.
    lo = jax.jit(jax.vmap(fw.loss, in_axes=(0, None, None, None, None)))
    same_t = timed(lambda: jax.block_until_ready(lo(u, kd, b32, feats, prob)))
    per_fwd = fwd_t / (len(rows) * (frames.shape[0] - 1))
    per_same = same_t / (len(starts) * (frames.shape[0] - 1))
    per_grad = grad_t / (len(starts) * (frames.shape[0] - 1))
    return {"sequence": seq.name, "frames": int(frames.shape[0]), "forward_settings": len(rows), "starts": len(starts),
            "sweep_forward_s": fwd_t, "gradient_s": grad_t, "same_program_forward_s": same_t,
            "sweep_ms_per_config_frame": 1e3 * per_fwd, "same_program_forward_ms_per_start_frame": 1e3 * per_same,
            "gradient_ms_per_start_frame": 1e3 * per_grad, "ratio_vs_sweep": per_grad / per_fwd,
            "ratio_vs_same_program": per_grad / per_same,
            # Counted: the larger of the two, the one less favourable to the gradient.
            "ratio": max(per_grad / per_fwd, per_grad / per_same)}


_DEFAULTS = {"targets": list(TARGETS), "frames": 40, "mode": "color", "particles": 64, "starts": 4, "steps": 8, "lr": 0.1,
             "folds": 3, "seeds": [0, 1, 2], "ratio": None, "histogram_gradient": "none", "name": "tune_reduced",
             "screen": None}


def _fraction(frac: float) -> str:
    """A budget fraction as the tables print it: ``1/3``, else ``%g`` (0.125, 0.25, 0.5, 1)."""
    return "1/3" if abs(frac - 1 / 3) < 1e-9 else format(frac, "g")


def _flags(a: dict) -> str:
    """The command-line flags of a recorded run that differ from the defaults
    (``histogram_gradient`` against ``"none"``, the default of the runs before it existed)."""
    out = []
    for k, d in _DEFAULTS.items():
        v = a.get(k, d)
        if v != d and v is not None:
            out.append(f" --{k.replace('_', '-')} " + (" ".join(map(str, v)) if isinstance(v, list) else str(v)))
    return "".join(out)


def render(doc: dict) -> str:
    """The tables of NAME.md from NAME.json (findings written by hand below them are kept by --render)."""
    import numpy as np

    a = doc["args"]
    r = doc["ratio"]
    lines = [
        "# Gradient search against random search at equal cost (issue 16)", "",
        f"**A reduced-size measurement** (2 CPU cores{', shared with other runs' if doc['load_start'] > 3 else ''}): "
        f"{len(doc['targets'])} targets ({', '.join(doc['targets'])}), the first {a['frames']} frames of each, preset "
        f"`{a['mode']}` at N = {a['particles']}, {a['folds']} folds of targets (fold seed 0: "
        f"{' | '.join(', '.join(f) for f in doc['folds'])}), seeds {', '.join(map(str, a['seeds']))}.", "",
        f"    nice -n 15 python experiments/tune_vs_random.py{_flags(a)}", "",
        f"on {doc['machine']}, Python {doc['python']}, jax {doc['jax']}, source {doc['source']} (+ working tree), "
        f"{doc['date']}; load average {doc['load_start']:.1f} at the start, {doc['load_end']:.1f} at the end; "
        f"{doc['wall_s'] / 60:.0f} min.", "",
        f"Searched: {', '.join(doc['names'])} (the rest at the preset's values). Random search: " + (
            f"the first P of `configurations(spec, {SCREEN_DRAWS}, seed)`" if a.get("screen") else
            "`jaxsal sweep --random P --seed s` draws (`sweepfile.configurations`)") +
        " from `experiments/sweeps/select_color.toml`'s ranges of these names:", "", "```toml", doc["ranges"], "```", "",
        f"Gradient search: `jaxsal.tune.cross_validate_search`, per fold {a['starts']} starts = " + (
            f"the {a['starts']} best by training AUC of the random search's own first {a['screen']} draws "
            "(`screen_top`), scored first and counted in the budget, so below "
            f"{a['screen']} settings' cost it is the random search" if a.get("screen") else
            f"`configurations(spec, {a['starts']}, seed)` (random draws from the same ranges)") + f", {a['steps']} Adam steps (lr {a['lr']} in the unconstrained coordinates), "
        f"box histograms differentiated as `histogram_gradient = \"{a.get('histogram_gradient', 'none')}\"` "
        "(`jaxsal.histogram`), "
        "all training targets in every step, iterates scored by true AUC from each step's own forward pass, the last by "
        "a forward sweep; each fold's choice is its best iterate by true AUC on its training targets within the budget.", "",
        "Cost per fold, in forward frames on the training targets. A forward-and-backward frame counts "
        f"**{r.get('ratio', r.get('given', math.nan)):.2f}** forward frames" + (
            f" (measured: {r['gradient_ms_per_start_frame']:.1f} ms per start-frame for the gradient, "
            f"{r['same_program_forward_ms_per_start_frame']:.1f} ms for the same program's forward pass, "
            f"{r['sweep_ms_per_config_frame']:.1f} ms per config-frame for the sweep's forward blocks of 8; the larger "
            "ratio is counted)" if "gradient_ms_per_start_frame" in r else f" (given: {r.get('note', 'measured apart')})") +
        f". Budget B = the gradient search's whole cost: {', '.join(f'{b:.0f}' for b in doc['runs'][0]['budget_per_fold'])} "
        f"forward frames per fold (seed {doc['runs'][0]['seed']}); the random search at budget b has scored the first "
        "floor(b / training frames) draws. Held-out scoring is the same for both and not counted.", "",
        f"Preset `{a['mode']}` (its own parameters, chosen earlier by CV on all 19 targets, so optimistic here): "
        f"mean AUC {doc['preset_auc']:.3f} on these targets.", "",
        "## Cross-validated AUC at a fraction of the budget", "",
        "| budget | random: settings per fold | random CV AUC (per seed) | random mean | gradient: last step seen | "
        "gradient CV AUC (per seed) | gradient mean |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in range(len(doc["runs"][0]["rows"])):  # the run's own fractions
        rows = [run["rows"][k] for run in doc["runs"]]
        frac = rows[0]["fraction"]
        ra = [x["random_cv_auc"] for x in rows]
        ga = [x["gradient_cv_auc"] for x in rows]
        fmt = lambda v: "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"  # noqa: E731
        lines.append(
            f"| {_fraction(frac)} B | {' / '.join(str(x['random_configs_per_fold']) for x in rows)} | {', '.join(map(fmt, ra))} | "
            f"**{fmt(float(np.nanmean(ra)) if not all(map(math.isnan, ra)) else math.nan)}** | "
            f"{' / '.join(str(x['gradient_last_step_per_fold']) for x in rows)} | {', '.join(map(fmt, ga))} | "
            f"**{fmt(float(np.nanmean(ga)) if not all(map(math.isnan, ga)) else math.nan)}** |")
    lines += ["", "## Inside the gradient searches", "",
              "| seed | fold | train AUC at step 0 (per start) | at the last step | best (step, start) | best train AUC | "
              "surrogate step 0 -> last (mean) | Spearman(surrogate, AUC) over iterates |", "|---|---|---|---|---|---|---|---|"]
    for run in doc["runs"]:
        for d in run["diagnostics"]:
            l0 = np.mean(d["loss_first"]) if d["loss_first"] else math.nan
            l1 = np.mean(d["loss_last"]) if d["loss_last"] else math.nan
            lines.append(f"| {run['seed']} | {d['fold']} | {', '.join(f'{v:.3f}' for v in d['train_auc_step0'])} | "
                         f"{', '.join(f'{v:.3f}' for v in d['train_auc_last'])} | ({d['best_step']}, {d['best_start']}) | "
                         f"{d['best_train_auc']:.3f} | {l0:.3f} -> {l1:.3f} | {d['spearman_loss_vs_auc']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    from jaxsal.config import HISTOGRAM_GRADIENTS

    d = _DEFAULTS  # one set of defaults for the parser and for the command line a results file prints (_flags)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--targets", nargs="+", default=d["targets"])
    ap.add_argument("--frames", type=int, default=d["frames"], help=f"first T frames of each target (default {d['frames']})")
    ap.add_argument("--mode", default=d["mode"])
    ap.add_argument("--particles", type=int, default=d["particles"])
    ap.add_argument("--starts", type=int, default=d["starts"])
    ap.add_argument("--steps", type=int, default=d["steps"])
    ap.add_argument("--lr", type=float, default=d["lr"])
    ap.add_argument("--folds", type=int, default=d["folds"])
    ap.add_argument("--seeds", type=int, nargs="+", default=d["seeds"])
    ap.add_argument("--histogram-gradient", choices=HISTOGRAM_GRADIENTS, default=d["histogram_gradient"],
                    help="the box histograms' derivative in the boxes (TrackerConfig.histogram_gradient; "
                         f"default {d['histogram_gradient']})")
    ap.add_argument("--screen", type=int, default=d["screen"], metavar="K",
                    help="screen the random search's first K draws and descend from the best --starts (screen_top)")
    ap.add_argument("--name", default=d["name"], help=f"results file stem under --out (default {d['name']}; "
                    "tune.md is the hand-written summary of the runs)")
    ap.add_argument("--ratio", type=float, help="skip the measurement, count a gradient frame as this many forward frames")
    ap.add_argument("--work", default="/tmp/jaxsal-tune-vs-random")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--render", action="store_true", help="only rewrite the tables of NAME.md from NAME.json")
    ap.add_argument("--ratio-only", action="store_true",
                    help="only measure the gradient frame's cost in forward frames for both histogram gradients, "
                         "interleaved (--ratio-rounds rounds on the first target), into OUT/tune_ratio.json")
    ap.add_argument("--ratio-rounds", type=int, default=2)
    args = ap.parse_args()
    if args.render:
        doc = json.loads((Path(args.out) / f"{args.name}.json").read_text())
        md = Path(args.out) / f"{args.name}.md"
        old = md.read_text() if md.is_file() else ""
        keep = old[old.index("## Findings"):] if "## Findings" in old else ""
        md.write_text(render(doc) + ("\n" + keep if keep else ""))
        return

    import jax
    import numpy as np

    from jaxsal import datasets, presets, sweep, sweepfile, tune
    from jaxsal.cli.common import enable_compile_cache
    from jaxsal.params import stack_params

    os.environ.setdefault("JAXSAL_JAX_CACHE", str(Path(args.work) / "xla"))
    enable_compile_cache(every=True)
    t_all = time.time()
    load0 = os.getloadavg()[0]
    config, base = presets.preset(args.mode, n_particles=args.particles)
    config = config.replace(histogram_gradient=args.histogram_gradient)
    key = jax.random.key(0)
    by_name = {s.name: s for s in datasets.list_sequences(DATA)}
    seqs = [tune.first_frames(by_name[n], args.frames) for n in args.targets]
    frames = {s.name: np.asarray(datasets.load_frames(s)) for s in seqs}
    load = lambda s: frames[s.name]  # noqa: E731
    names_s = [s.name for s in seqs]
    parts = [] if args.ratio_only else sweep.folds(len(seqs), args.folds, 0)
    f_train = [sum(seqs[j].num_frames - 1 for j in range(len(seqs)) if j not in set(p.tolist())) for p in parts]
    spec, ranges_text = _spec(args.mode, args.particles)
    work = Path(args.work)
    programs = sweep.Programs()

    if args.ratio_only:
        draws = sweepfile.configurations(spec, sweep.DEFAULT_BLOCK, 0)
        x = np.asarray([[d[n] for n in NAMES] for d in draws])
        rounds = {}
        for _ in range(args.ratio_rounds):
            for mode in HISTOGRAM_GRADIENTS:
                cfg = config.replace(histogram_gradient=mode)
                rounds.setdefault(mode, []).append(_ratio(key, cfg, base, seqs[0], frames[seqs[0].name], x[: args.starts], x,
                                                          reps=5))
                print(mode, f"{rounds[mode][-1]['ratio']:.2f}", flush=True)
        doc = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs", "jax": jax.__version__,
               "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "load_start": load0,
               "load_end": os.getloadavg()[0], "args": vars(args), "rounds": rounds,
               "ratio": {m: max(r["ratio"] for r in v) for m, v in rounds.items()}}
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "tune_ratio.json").write_text(json.dumps(doc, indent=1, default=float) + "\n")
        print("ratio (the largest round, the least favourable to the gradient):", doc["ratio"], flush=True)
        return
    if args.ratio is None:
        draws = sweepfile.configurations(spec, sweep.DEFAULT_BLOCK, 0)
        x = np.asarray([[d[n] for n in NAMES] for d in draws])
        t0 = time.time()
        ratio_doc = _ratio(key, config, base, seqs[0], frames[seqs[0].name], x[: args.starts], x)
        ratio_doc["wall_s"] = time.time() - t0
        r = ratio_doc["ratio"]
    else:
        ratio_doc, r = {"given": args.ratio}, float(args.ratio)
    print(f"gradient frame = {r:.2f} forward frames {ratio_doc}", flush=True)

    preset_ev = sweep.evaluate_params(key, config, stack_params([{}], base), seqs, store=work / "store",
                                      load_frames=load)
    preset_auc = float(np.mean(preset_ev.auc[0]))

    runs = []
    for seed in args.seeds:
        t_seed = time.time()
        # Gradient: one search per fold, from S draws of the same ranges (configurations(spec, S, seed)).
        # With --screen K: the random search's own first K draws, the best --starts of them descended. The draws of
        # `configurations` are not prefixes of one another (each name draws all K values in turn), so with --screen
        # both searches take theirs from one list of SCREEN_DRAWS draws.
        shared = sweepfile.configurations(spec, SCREEN_DRAWS, seed) if args.screen else None
        draws0 = shared[: args.screen] if args.screen else sweepfile.configurations(spec, args.starts, seed)
        starts = np.asarray([[d[n] for n in NAMES] for d in draws0])
        tag = f"{args.histogram_gradient}{f'-screen{args.screen}' if args.screen else ''}-seed{seed}"
        tcv = tune.cross_validate_search(key, config, base, NAMES, seqs, starts, k=args.folds, fold_seed=0, final=False,
                                         out=work / tag, programs=programs, steps=args.steps, learning_rate=args.lr,
                                         load_frames=load, screen_top=args.starts if args.screen else None)
        t_tune = time.time() - t_seed
        budget = [s.cost.total(r) for s in tcv.searches]  # per fold, forward frames
        # Random: enough draws for the largest fold budget.
        p_max = max(int(math.floor(b / f)) for b, f in zip(budget, f_train))
        draws = shared[:p_max] if args.screen else sweepfile.configurations(spec, p_max, seed)
        t1 = time.time()
        rnd = sweep.evaluate_params(key, config, stack_params([{n: d[n] for n in NAMES} for d in draws], base), seqs,
                                    store=work / "store", load_frames=load)
        t_rand = time.time() - t1
        rows = []
        for frac in FRACTIONS:
            # Random at this budget: per fold, the first floor(frac B_i / F_train_i) draws.
            per_seq_r, per_seq_g, n_cfg, steps_seen = {}, {}, [], []
            for i, test in enumerate(parts):
                p = int(math.floor(frac * budget[i] / f_train[i]))
                n_cfg.append(p)
                if p >= 1:
                    cv = sweep.cross_validate(rnd.auc[:p], names_s, fold_indices=[test, np.setdiff1d(np.arange(len(seqs)), test)])
                    per_seq_r.update({names_s[j]: cv.per_sequence[names_s[j]] for j in test})
                s = tcv.searches[i]
                bi = s.best_until(frac * budget[i], r)
                if bi is not None:
                    it = s.iterates[bi]
                    steps_seen.append(max(q.step for q in s.iterates if q.cost.total(r) <= frac * budget[i]))
                    ev = sweep.evaluate_params(key, config, stack_params([it.values], base), [seqs[j] for j in test],
                                               store=work / tag, load_frames=load)
                    per_seq_g.update({names_s[j]: float(ev.auc[0, c]) for c, j in enumerate(test)})
                else:
                    steps_seen.append(None)
            mean = lambda d: float(np.mean(list(d.values()))) if len(d) == len(seqs) else math.nan  # noqa: E731
            rows.append({"fraction": frac, "random_configs_per_fold": n_cfg, "random_cv_auc": mean(per_seq_r),
                         "gradient_last_step_per_fold": steps_seen, "gradient_cv_auc": mean(per_seq_g),
                         "random_per_sequence": per_seq_r, "gradient_per_sequence": per_seq_g})
        # Diagnostics: does the surrogate track the true AUC, and does descent move the AUC?
        diag = []
        for i, s in enumerate(tcv.searches):
            its = [q for q in s.iterates if np.isfinite(q.loss)]
            lo = np.asarray([q.loss for q in its])
            au = np.asarray([q.mean_auc for q in its])
            rank = lambda v: np.argsort(np.argsort(v))  # noqa: E731
            rho = float(np.corrcoef(rank(lo), rank(au))[0, 1]) if len(its) > 2 and np.ptp(lo) > 0 and np.ptp(au) > 0 else math.nan
            first = [q.mean_auc for q in s.iterates if q.step == 0]
            last = [q.mean_auc for q in s.iterates if q.step == s.steps_done]
            diag.append({"fold": i, "train": s.sequences, "loss_first": s.losses[0].tolist() if len(s.losses) else None,
                         "loss_last": s.losses[-1].tolist() if len(s.losses) else None,
                         "train_auc_step0": first, "train_auc_last": last, "best_step": s.iterates[s.best].step,
                         "best_start": s.iterates[s.best].start, "best_train_auc": s.iterates[s.best].mean_auc,
                         "spearman_loss_vs_auc": rho, "stopped": s.stopped})
        runs.append({"seed": seed, "budget_per_fold": budget, "random_configs": p_max, "rows": rows, "diagnostics": diag,
                     "tune_wall_s": t_tune, "random_wall_s": t_rand, "gradient_frames": tcv.cost.gradient_frames})
        print(json.dumps({k: runs[-1][k] for k in ("seed", "budget_per_fold", "random_configs", "tune_wall_s", "random_wall_s")}),
              flush=True)
        for row in rows:
            print(f"  {row['fraction']:.3f}: random {row['random_cv_auc']:.3f}  gradient {row['gradient_cv_auc']:.3f}", flush=True)

    load1 = os.getloadavg()[0]
    try:
        rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = "?"
    doc = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs", "python": platform.python_version(),
           "jax": jax.__version__, "source": rev, "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "load_start": load0, "load_end": load1, "wall_s": time.time() - t_all, "args": vars(args), "targets": names_s,
           "folds": [[names_s[j] for j in p] for p in parts], "train_frames_per_fold": f_train, "names": list(NAMES),
           "ranges": ranges_text, "ratio": ratio_doc, "preset_auc": preset_auc, "runs": runs}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps(doc, indent=1, default=float) + "\n")
    (out / f"{args.name}.md").write_text(render(doc))
    print(f"wrote {out / args.name}.json in {doc['wall_s']:.0f}s", flush=True)


if __name__ == "__main__":
    main()
