"""Reproduce the paper's Tables 1-2: ASVM vs Online (Cauwenberghs-Poggio) vs batch libsvm.

Streams each training set through Algorithm 2 (paper §5.1) with ``k`` samples
per retraining round, picks C (and the RBF width p) on a validation split of
the training data, l = 4, and reports training / test accuracy, training
time, support vectors and samples kept, over 5 random splits (mean +- std),
with the paper's figures beside.

    .venv/bin/python experiments/svm_tables.py [--splits 5] [--rounds 1,16] [--select libsvm|own] [--quick]
    .venv/bin/python experiments/svm_tables.py --pilot [--splits 2]  # the round-size study (training data only)
    .venv/bin/python experiments/svm_tables.py --md-only   # rewrite the markdown from the json
    .venv/bin/python experiments/svm_tables.py --xla-default  # the same at JAX's default XLA flags

XLA flags. The script raises XLA:CPU's small-while-loop hoisting bound
(``XLA_HOIST_BYTES`` below) before JAX starts: the solver's loops then run as one
compiled kernel each instead of one kernel per operation per trip (up to
~2x faster fits), with bit-identical results. ``--xla-default`` runs without it and
writes svm_tables_xla_default.{md,json}, so both are measured and compared.

Writes experiments/results/svm_tables.{md,json}.

Round size (``--rounds``). The samples per retraining round, ``k``, is a
parameter of Algorithm 2 as run here (``ASVMClassifier(round_size=k)``):
each one-vs-one pair retrains after every k samples of its own sub-stream,
then runs Step 3. ``k = 1`` is Algorithm 2 literally (retrain after every
addition). The recommended size, ``K_REC``, is chosen by ``--pilot``
without test data: on every row and split, each candidate k in
``PILOT_K`` streams the first 75 % of the training split and is scored on
the last 25 %, beside libsvm trained on the same 75 %. K_REC is the
smallest k whose validation accuracy is within 1 point of libsvm's on
average over the splits of every row (else the k with the best worst row;
the pilot table in svm_tables.md; the tables use the pilot's choice when
the json holds one). The argument behind it: a non-SV leaves after l
rounds, i.e. after ``l k`` later arrivals; with k = 1 that is 4 samples,
far too few for the solution of a stream of hundreds to settle, so samples
that the final model needs leave early; with ``l k`` of the order of the
number of SVs of a pair the model has moved far enough before a sample is
judged.

Selection (``--select``). ``libsvm`` (default): every algorithm uses the
(C, p) that libsvm picks on the validation split (last 25 % of the
training split, trained on the first 75 %), so the rows compare solvers at
equal hyperparameters (Online's exact solution is libsvm's anyway).
``own``: ASVM picks its own (C, p) with its streamed grid (all
configurations x all pairs in one compiled call); about 4x the run time.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import time
from collections import Counter
from itertools import combinations
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA
import jax

jax.config.update("jax_enable_x64", True)  # float64 like libsvm / the NumPy baseline (see ASVMClassifier.dtype)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import sklearn  # noqa: E402
from sklearn.svm import SVC  # noqa: E402

from jaxsal import svm, xla_flags  # noqa: E402
from jaxsal.svm.online import OnlineSVC  # noqa: E402

UCI = Path(__file__).resolve().parents[2] / "shared" / "data" / "uci"
OUT = Path(__file__).resolve().parent / "results"

# Paper figures: (C or (C, p), train %, test %, CPU s) for Online and ASVM.
PAPER = {
    ("linear", "liver"): {"size": "250/95", "Online": (100, 98.41, 96.82, 2.4430), "ASVM": (20, 99.74, 97.14, 1.5079)},
    ("linear", "letter"): {"size": "500/100", "Online": (10, 98.12, 90.43, 3.6875), "ASVM": (10, 96.43, 92.14, 1.8594)},
    ("linear", "pendigits"): {"size": "700/500", "Online": (10, 78.18, 75.71, 4.8156), "ASVM": (10, 81.16, 79.23, 1.4063)},
    ("linear", "tictactoe"): {"size": "800/158", "Online": (100, 76.41, 70.42, 8.8126), "ASVM": (10, 89.13, 82.45, 1.3468)},
    ("linear", "pima"): {"size": "800/200 (x21)", "Online": (100, 90.14, 86.50, 15.4012), "ASVM": (100, 92.50, 87.81, 1.8500)},
    ("rbf", "iris"): {"size": "150/50", "Online": ((100, 0.5), 98.00, 92.34, 1.6209), "ASVM": ((20, 0.025), 100.0, 97.74, 1.0013)},
    ("rbf", "liver"): {"size": "220/125", "Online": ((100, 0.01), 97.13, 94.72, 3.0049), "ASVM": ((100, 0.05), 100.0, 96.75, 1.9227)},
    ("rbf", "letter"): {"size": "400/200", "Online": ((10, 0.025), 96.40, 88.34, 5.8750), "ASVM": ((20, 0.025), 100.0, 91.50, 2.2406)},
    ("rbf", "waveform"): {"size": "400/200", "Online": ((10, 0.025), 96.40, 88.34, 5.8750), "ASVM": ((20, 0.025), 100.0, 91.50, 2.2406)},
    ("rbf", "pendigits"): {"size": "700/300", "Online": ((10, 0.025), 82.12, 70.60, 9.3198), "ASVM": ((100, 0.05), 88.34, 79.60, 2.7969)},
}
# Our (train, test) sizes; notes where the paper's are impossible.
SIZES = {
    ("linear", "liver"): (250, 95), ("linear", "letter"): (500, 100), ("linear", "pendigits"): (700, 500),
    ("linear", "tictactoe"): (800, 158), ("linear", "pima"): (600, 168),
    ("rbf", "iris"): (100, 50), ("rbf", "liver"): (220, 125), ("rbf", "letter"): (400, 200),
    ("rbf", "waveform"): (400, 200), ("rbf", "pendigits"): (700, 300),
}
NOTES = {
    "pima": "Pima has 768 x 8 samples, not 800 + 200 x 21: we use 600 train / 168 test.",
    "iris": "Iris has 150 samples, not 150 + 50: we use 100 train / 50 test.",
    "waveform": "The paper's Waveform row repeats its Letter row figure for figure; we run Waveform (v1, 21 features, 3 classes).",
    "letter": "Letter: 26 classes (325 one-vs-one pairs); train/test drawn at random from the 20000 rows.",
    "pendigits": "Pendigits: train drawn from pendigits.tra, test from pendigits.tes.",
    "liver": "Liver: BUPA, class = the 7th ('selector') column, as most papers do.",
    "tictactoe": "Tic-tac-toe: each of the 9 squares one-hot encoded (x/o/b), 27 features.",
}
C_LIN = [0.1, 1.0, 10.0, 100.0]
C_RBF = [1.0, 10.0, 20.0, 100.0]
P_RBF = [0.01, 0.025, 0.05, 0.1]
L_THRESH = 4.0
# XLA:CPU runs a while loop's body one kernel (thunk) at a time unless the body moves under
# 1 KiB per trip; this bound makes every loop of the SMO solver one compiled kernel: ~2x faster
# fits, results bit-identical (svm_tables_xla_default.md is the run without it, `--xla-default`).
XLA_HOIST_BYTES = 10**9
K_REC = 64  # recommended samples per retraining round: the --pilot choice (module docstring)
PILOT_K = (1, 4, 16, 64)
N_ITER, FINAL_ITER, TOL = 2000, 20000, 1e-3  # SMO caps per round / final retraining; rounds stop at tol
SEEDS0 = 1000


def load(name):
    """(X float64, y labels) from the original UCI files (pendigits: tra, tes)."""
    if name == "iris":
        raw = [r.split(",") for r in (UCI / "iris/iris.data").read_text().split("\n") if r.strip()]
        return np.array([r[:4] for r in raw], float), np.array([r[4] for r in raw])
    if name == "liver":
        a = np.loadtxt(UCI / "liver-disorders/bupa.data", delimiter=",")
        return a[:, :6], a[:, 6].astype(int)
    if name == "letter":
        raw = np.genfromtxt(UCI / "letter/letter-recognition.data", delimiter=",", dtype=str)
        return raw[:, 1:].astype(float), raw[:, 0]
    if name == "pendigits":
        tr = np.loadtxt(UCI / "pendigits/pendigits.tra", delimiter=",")
        te = np.loadtxt(UCI / "pendigits/pendigits.tes", delimiter=",")
        return (tr[:, :16], tr[:, 16].astype(int)), (te[:, :16], te[:, 16].astype(int))
    if name == "tictactoe":
        raw = np.genfromtxt(UCI / "tic-tac-toe/tic-tac-toe.data", delimiter=",", dtype=str)
        X = np.concatenate([(raw[:, :9] == v).astype(float) for v in "xob"], axis=1)
        return X, raw[:, 9]
    if name == "pima":
        a = np.loadtxt(UCI / "pima/pima-indians-diabetes.data", delimiter=",")
        return a[:, :8], a[:, 8].astype(int)
    if name == "waveform":
        a = np.loadtxt(UCI / "waveform/waveform.data", delimiter=",")
        return a[:, :21], a[:, 21].astype(int)
    raise KeyError(name)


def split(name, data, ntr, nte, rng):
    if name == "pendigits":
        (Xa, ya), (Xb, yb) = data
        i, j = rng.permutation(len(ya))[:ntr], rng.permutation(len(yb))[:nte]
        Xtr, ytr, Xte, yte = Xa[i], ya[i], Xb[j], yb[j]
    else:
        X, y = data
        perm = rng.permutation(len(y))
        Xtr, ytr, Xte, yte = X[perm[:ntr]], y[perm[:ntr]], X[perm[ntr:ntr + nte]], y[perm[ntr:ntr + nte]]
    mu, sd = Xtr.mean(0), Xtr.std(0)
    sd = np.where(sd > 0, sd, 1.0)
    return (Xtr - mu) / sd, ytr, (Xte - mu) / sd, yte


def grid_of(kernel):
    if kernel == "linear":
        return [(c, 1.0) for c in C_LIN]
    return [(c, p) for c in C_RBF for p in P_RBF]


def budget(code, pairs, multiple=32):
    """The largest pair's stream length, rounded up: the budget never binds."""
    n = max(int(np.sum((code == a) | (code == b))) for a, b in pairs)
    return -(-n // multiple) * multiple


@functools.partial(jax.jit, static_argnames=("kernel", "B", "k"))
def _fit_grid(params, Xs, ys, ms, Xp, yp, mp, Xval, *, kernel, B, k):
    """Decision values on Xval (G, m, P) of every grid configuration (leading axis of params)."""
    s0 = svm.init(B, Xs.shape[-1], dtype=Xs.dtype)
    states = jax.tree.map(lambda a: jnp.broadcast_to(a, (Xs.shape[0],) + a.shape), s0)

    def one(p):
        _, model = svm.stream_pairs(states, Xs, ys, ms, Xp, yp, mp, p, kernel=kernel, n_iter=N_ITER,
                                    final_iter=FINAL_ITER, round_size=k, early_exit=True)
        return svm.decision_pairs(model, p, Xval, kernel=kernel)

    return jax.vmap(one)(params)


def asvm_grid_accuracy(kernel, grid, Xtr, code, Xval, code_val, n_classes, pairs, k, B, l=L_THRESH):
    """Validation accuracy of every grid configuration: all configs x all pairs in one compiled call."""
    f = jnp.float64
    params = svm.SVMParams(C=jnp.array([g[0] for g in grid], f), gamma=jnp.array([g[1] for g in grid], f),
                           l=jnp.full(len(grid), l, f), tol=jnp.full(len(grid), TOL, f))
    Xs, ys, ms, (Xp, yp, npd) = svm.pair_rounds(Xtr, code, pairs, k)
    mp = np.arange(k)[None, :] < npd[:, None]
    dec = np.asarray(_fit_grid(params, Xs, ys, ms, Xp, yp, mp, Xval, kernel=kernel, B=B, k=k))
    return [float(np.mean(np.argmax(svm.ovo_vote(dec[g], pairs, n_classes)[0], 1) == code_val))
            for g in range(len(grid))]


def libsvm_grid_accuracy(kernel, grid, Xa, ya, Xv, yv):
    return [SVC(kernel=kernel, C=c, gamma=p, tol=TOL).fit(Xa, ya).score(Xv, yv) for c, p in grid]


def libsvm_pair_svs(clf):
    """Support vectors summed over one-vs-one pairs (a sample counts once per pair)."""
    k = len(clf.classes_)
    if k == 2:
        return int(len(clf.support_))
    starts = np.concatenate([[0], np.cumsum(clf.n_support_)])
    tot = 0
    for i, j in combinations(range(k), 2):
        ci = clf.dual_coef_[j - 1, starts[i]:starts[i + 1]]
        cj = clf.dual_coef_[i, starts[j]:starts[j + 1]]
        tot += int(np.sum(ci != 0) + np.sum(cj != 0))
    return tot


def _parts(kernel, name, data, ntr, nte, seed):
    Xtr, ytr, Xte, yte = split(name, data, ntr, nte, np.random.default_rng(seed))
    classes = np.unique(ytr)
    code = np.searchsorted(classes, ytr)
    pairs = list(combinations(range(len(classes)), 2))
    nval = ntr // 4
    sub, val = np.arange(ntr - nval), np.arange(ntr - nval, ntr)
    return Xtr, ytr, Xte, yte, classes, code, pairs, sub, val


def _asvm(kernel, C, p, B, l, k):
    return svm.ASVMClassifier(kernel=kernel, C=C, gamma=p, budget=B, l=l, round_size=k, n_iter=N_ITER,
                              final_iter=FINAL_ITER, tol=TOL, early_exit=True, dtype="float64")


def run_one(kernel, name, data, ntr, nte, seed, rounds, select="libsvm", reps=2):
    Xtr, ytr, Xte, yte, classes, code, pairs, sub, val = _parts(kernel, name, data, ntr, nte, seed)
    grid = grid_of(kernel)
    acc_l = libsvm_grid_accuracy(kernel, grid, Xtr[sub], ytr[sub], Xtr[val], ytr[val])
    cl, pl = grid[int(np.argmax(acc_l))]
    res = {}
    Bsel = B = budget(code, pairs, 64)  # rounded to 64: one compilation for (nearly) every split
    variants = [(f"ASVM k={k}", k, L_THRESH) for k in rounds] + [(f"ASVM k={rounds[-1]} l=inf", rounds[-1], np.inf)]
    chosen = {}
    for tag, k, lv in variants:
        t_sel = 0.0
        if lv == np.inf:  # same configuration as its l = 4 row: isolates what the removals cost
            ca, pa = chosen[rounds[-1]]
        elif select == "own":
            t0 = time.perf_counter()
            acc_a = asvm_grid_accuracy(kernel, grid, Xtr[sub], code[sub], Xtr[val], code[val], len(classes),
                                       pairs, k, Bsel)
            t_sel = time.perf_counter() - t0
            ca, pa = grid[int(np.argmax(acc_a))]
        else:
            ca, pa = cl, pl
        chosen[k] = (ca, pa)
        clf = _asvm(kernel, ca, pa, B, lv, k)
        t0 = time.perf_counter()
        jax.block_until_ready(clf.fit(Xtr, ytr).states_)  # compiles (l is a traced leaf: l=inf reuses k's program)
        t_first = time.perf_counter() - t0
        times = []
        for _ in range(reps if lv != np.inf else 0):  # the l=inf row is there for its accuracy: its first call
            t0 = time.perf_counter()
            jax.block_until_ready(clf.fit(Xtr, ytr).states_)
            times.append(time.perf_counter() - t0)
        t_asvm = float(np.median(times)) if times else t_first
        res[tag] = dict(C=ca, p=pa, train=clf.score(Xtr, ytr), test=clf.score(Xte, yte), time=t_asvm,
                        compile=max(t_first - t_asvm, 0.0), svs=int(clf.n_support_.sum()),
                        kept=int(clf.n_kept_.sum()), select_time=t_sel)
    t0 = time.perf_counter()
    onl = OnlineSVC(C=cl, kernel=kernel, gamma=pl).fit(Xtr, ytr)
    t_onl = time.perf_counter() - t0
    res["Online"] = dict(C=cl, p=pl, train=onl.score(Xtr, ytr), test=onl.score(Xte, yte), time=t_onl,
                         svs=int(onl.n_support), kept=int(sum(m.n for m in onl.models_)))
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        ref = SVC(kernel=kernel, C=cl, gamma=pl, tol=TOL).fit(Xtr, ytr)
        times.append(time.perf_counter() - t0)
    pair_n = int(sum(np.sum((code == a) | (code == b)) for a, b in pairs))
    res["libsvm"] = dict(C=cl, p=pl, train=ref.score(Xtr, ytr), test=ref.score(Xte, yte),
                         time=float(np.median(times)), svs=libsvm_pair_svs(ref), kept=pair_n)
    return res


def pilot_one(kernel, name, data, ntr, nte, seed, ks, select="libsvm"):
    """Round-size study on the training split only: validation accuracy per k, and libsvm's.

    ``select="libsvm"``: every k at libsvm's validation choice of (C, p); ``"own"``: each k's best over the grid.
    """
    Xtr, ytr, _, _, classes, code, pairs, sub, val = _parts(kernel, name, data, ntr, nte, seed)
    grid = grid_of(kernel)
    acc_l = libsvm_grid_accuracy(kernel, grid, Xtr[sub], ytr[sub], Xtr[val], ytr[val])
    out = {"libsvm": max(acc_l)}
    cl, pl = grid[int(np.argmax(acc_l))]
    B = budget(code[sub], [(a, b) for a, b in pairs], 64)
    for k in ks:
        t0 = time.perf_counter()
        if select == "own":
            acc = asvm_grid_accuracy(kernel, grid, Xtr[sub], code[sub], Xtr[val], code[val], len(classes), pairs,
                                     k, B)
            out[str(k)] = max(acc)
        else:
            out[str(k)] = _asvm(kernel, cl, pl, B, L_THRESH, k).fit(Xtr[sub], ytr[sub]).score(Xtr[val], ytr[val])
        out[f"time {k}"] = time.perf_counter() - t0
    return out


def pilot_choice(res, ks):
    """The rule fixed before the pilot ran: the smallest k whose mean validation accuracy is within
    1 point of libsvm's on every row; if there is none, the k with the best worst row (smaller on ties).

    Returns:
        (k, {k: worst row's ASVM - libsvm in points}).
    """
    worst = {}
    for k in ks:
        worst[k] = min(100 * (np.mean([r[str(k)] for r in runs]) - np.mean([r["libsvm"] for r in runs]))
                       for runs in res.values())
    ok = [k for k in ks if worst[k] >= -1.0]
    return (ok[0] if ok else max(ks, key=lambda k: (worst[k], -k))), worst


def summarise(runs):
    out = {}
    for alg in runs[0]:
        d = {}
        for key in ("train", "test", "time", "svs", "kept", "compile", "select_time"):
            if key in runs[0][alg]:
                v = np.array([r[alg][key] for r in runs], float)
                d[key] = (float(v.mean()), float(v.std()))
        d["params"] = [(r[alg]["C"], r[alg]["p"]) for r in runs]
        out[alg] = d
    return out


def fmt_params(kernel, ps):
    cnt = Counter(ps)
    return ", ".join((f"{c:g}" if kernel == "linear" else f"({c:g}, {p:g})") + (f" x{n}" if n > 1 else "")
                     for (c, p), n in cnt.most_common())


def _meta(nsplit, t_all, load0, extra=None):
    m = dict(load_avg_end=list(os.getloadavg()), load_avg_start=load0, machine=platform.machine(),
             node=platform.node(), cores=len(os.sched_getaffinity(0)), python=platform.python_version(),
             jax=jax.__version__, numpy=np.__version__, sklearn=sklearn.__version__, splits=nsplit,
             l=L_THRESH, n_iter=N_ITER, final_iter=FINAL_ITER, tol=TOL, grid_linear=C_LIN,
             grid_rbf=[C_RBF, P_RBF], total_seconds=time.perf_counter() - t_all,
             xla_flags=os.environ.get("XLA_FLAGS", ""))
    m.update(extra or {})
    return m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--splits", type=int, default=5)
    ap.add_argument("--rounds", default="", help="round sizes k to report (the last one gets the l=inf row); "
                    "default: 1 and the pilot's choice")
    ap.add_argument("--quick", action="store_true", help="1 split, for smoke tests")
    ap.add_argument("--only", default="", help="comma list of kernel:name")
    ap.add_argument("--pilot", action="store_true", help="the round-size study on validation data only")
    ap.add_argument("--select", choices=("libsvm", "own"), default="libsvm",
                    help="(C, p) for ASVM: libsvm's validation choice (default) or ASVM's own streamed grid")
    ap.add_argument("--reps", type=int, default=2, help="timed ASVM fits after the compiling one (median)")
    ap.add_argument("--md-only", action="store_true", help="rewrite the markdown from the json")
    ap.add_argument("--xla-default", action="store_true",
                    help="JAX's default XLA flags (no loop hoisting); writes svm_tables_xla_default.{md,json}")
    args = ap.parse_args()
    if not args.xla_default:  # before JAX starts its CPU backend
        xla_flags.apply(threshold=XLA_HOIST_BYTES)
    path = OUT / ("svm_tables_xla_default.json" if args.xla_default else "svm_tables.json")
    old = json.loads(path.read_text()) if path.exists() else {}
    if args.md_only:
        write_md(old, path.with_suffix(".md"))
        return
    main_json = OUT / "svm_tables.json"
    if args.xla_default and "pilot" not in old and main_json.exists():  # the round-size study's choice
        pilot = json.loads(main_json.read_text()).get("pilot")
        if pilot:
            old["pilot"] = pilot
    nsplit = 1 if args.quick else args.splits
    keys = list(SIZES) if not args.only else [tuple(k.split(":")) for k in args.only.split(",")]
    if args.rounds:
        rounds = [int(k) for k in args.rounds.split(",")]
    else:  # k = 1 and the pilot's choice (K_REC if no pilot has run)
        rounds = [1, old["pilot"]["k_rec"] if "pilot" in old else K_REC]
    load0 = list(os.getloadavg())
    cache, results = {}, {}
    t_all = time.perf_counter()
    for kernel, name in keys:
        if name not in cache:
            cache[name] = load(name)
        ntr, nte = SIZES[(kernel, name)]
        if args.pilot:
            runs = [pilot_one(kernel, name, cache[name], ntr, nte, SEEDS0 + sp, PILOT_K, args.select)
                    for sp in range(nsplit)]
            results[f"{kernel}:{name}"] = runs
            print(kernel, name, {k: round(float(np.mean([r[k] for r in runs])), 4) for k in runs[0]}, flush=True)
            continue
        runs = [run_one(kernel, name, cache[name], ntr, nte, SEEDS0 + sp, rounds, args.select, args.reps)
                for sp in range(nsplit)]
        results[f"{kernel}:{name}"] = {"runs": runs, "summary": summarise(runs), "size": [ntr, nte]}
        s = results[f"{kernel}:{name}"]["summary"]
        print(f"{kernel:6s} {name:10s} " + "  ".join(
            f"{a}: test {100 * s[a]['test'][0]:.2f}% t {s[a]['time'][0]:.3f}s" for a in s), flush=True)
    if args.pilot:
        k_rec, worst = pilot_choice(results, PILOT_K)
        old["pilot"] = {"meta": _meta(nsplit, t_all, load0, {"k": list(PILOT_K), "select": args.select}),
                        "results": results,
                        "k_rec": k_rec, "worst": {str(k): v for k, v in worst.items()}}
        print("pilot choice: k =", k_rec, worst, flush=True)
    else:
        k_rec = old["pilot"]["k_rec"] if "pilot" in old else K_REC
        old.update(meta=_meta(nsplit, t_all, load0, {"rounds": rounds, "k_rec": k_rec, "select": args.select,
                                                     "reps": args.reps}), results=results)
    OUT.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(old, indent=1))
    write_md(old, path.with_suffix(".md"))


def _pilot_md(pilot):
    meta, res = pilot["meta"], pilot["results"]
    ks = [str(k) for k in meta["k"]]
    L = ["\n## Round-size study (training data only; `--pilot`)\n",
         f"Each row: {meta['splits']} splits (seeds {SEEDS0}-{SEEDS0 + meta['splits'] - 1}, training parts only); "
         "ASVM streams the first 75 % of the training split with k samples per round (l = 4, retrained to tol) and "
         "is scored on the last 25 %, "
         + ("at every grid (C, p); the best validation accuracy over the grid is shown as ASVM - libsvm (points), "
            "libsvm's best on the same split beside it. " if meta.get("select") == "own" else
            "at the (C, p) libsvm picks on that validation split; shown as ASVM - libsvm (points, mean over the "
            "splits), libsvm's validation accuracy beside it. ")
         + "The rule, fixed before the run: the smallest k within 1 point on every row. "
         f"Load average {meta['load_avg_start'][0]:.1f} / {meta['load_avg_end'][0]:.1f} (start / end).\n",
         "| row | libsvm val % | " + " | ".join(f"k={k}" for k in ks) + " |",
         "|---|---|" + "---|" * len(ks)]
    worst = {k: 0.0 for k in ks}
    for key, runs in res.items():
        lib = np.mean([r["libsvm"] for r in runs])
        cells = []
        for k in ks:
            dv = 100 * (np.mean([r[k] for r in runs]) - lib)
            worst[k] = min(worst[k], dv)
            cells.append(f"{dv:+.2f}")
        L.append(f"| {key} | {100 * lib:.2f} | " + " | ".join(cells) + " |")
    L.append("| worst row | | " + " | ".join(f"{worst[k]:+.2f}" for k in ks) + " |")
    t = {k: sum(np.mean([r[f'time {k}'] for r in runs]) for runs in res.values()) for k in ks}
    L.append("| grid time, s (all rows) | | " + " | ".join(f"{t[k]:.1f}" for k in ks) + " |")
    ok = [k for k in ks if worst[k] >= -1.0]
    L.append(f"\nSmallest k within 1 point of libsvm on every row (validation): {ok[0] if ok else 'none'}; "
             f"the rule (smallest such k, else the best worst row) chose k = {pilot['k_rec']}.")
    return L


def _xla_md(meta):
    flags = meta.get("xla_flags", "")
    if xla_flags.small_loops(XLA_HOIST_BYTES) in flags:
        return (f"XLA flags: `XLA_FLAGS={flags}`: XLA:CPU runs each while loop of the solver as one compiled "
                "kernel instead of one kernel per operation per trip (its default hoists only loops whose body "
                "moves under 1 KiB); the fits' results are bit-identical to JAX's defaults, and faster (the same tables at "
                "the defaults, `--xla-default`: svm_tables_xla_default.md; compare each row's times).\n")
    return (f"XLA flags: JAX's defaults (`XLA_FLAGS={flags!r}`; run with `--xla-default`). The main tables "
            "(svm_tables.md) run with XLA:CPU's loop hoisting raised, see there.\n")


def write_md(d, path=None):
    L = ["# Tables 1-2 reproduced: ASVM vs Online (Cauwenberghs-Poggio) vs batch libsvm\n"]
    if "results" in d:
        meta, results = d["meta"], d["results"]
        ks = meta["rounds"]
        L += [f"Machine: {_machine.cpu()} ({meta['node']}, {meta['cores']} cores), JAX {meta['jax']} on CPU, NumPy "
              f"{meta['numpy']}, scikit-learn {meta['sklearn']} (libsvm), Python {meta['python']}. "
              f"{meta['splits']} random splits per row (seeds {SEEDS0}-{SEEDS0 + meta['splits'] - 1}), mean +- std. "
              f"Total run {meta['total_seconds']:.0f} s; load average {meta['load_avg_start'][0]:.1f} at the start, "
              f"{meta['load_avg_end'][0]:.1f} at the end (the cores are shared with other jobs, so times are noisy; "
              "compare ratios within a row, measured in the same run).\n",
              _xla_md(meta),
              "Setup: features standardised on the training split; the training set is streamed in order. ASVM "
              f"(`jaxsal.svm.ASVMClassifier`): one Algorithm 2 round per k samples of each one-vs-one pair's stream "
              f"(k = {' and '.join(map(str, ks))}; k = 1 is the paper literally), each round retrained by "
              f"warm-started SMO until the KKT violation is below tol = {meta['tol']:g} (cap {meta['n_iter']}), "
              f"l = {meta['l']:g}; the model is the stream's state with the last, incomplete round added and "
              f"retrained to tol (cap {meta['final_iter']}). Online: exact Cauwenberghs-Poggio increments "
              "(`jaxsal.svm.online`, NumPy float64). C (and p) chosen on a validation split (last 25 % of the "
              "training split, trained on the first 75 %): "
              f"linear C in {meta['grid_linear']}, RBF C in {meta['grid_rbf'][0]} x p in {meta['grid_rbf'][1]}. "
              + ("ASVM selects with its own streamed grid (all configurations x all class pairs in one compiled "
                 "call); Online's exact solution is libsvm's, so it uses libsvm's selection. "
                 if meta.get("select") == "own" else
                 "Every algorithm uses libsvm's choice (`--select libsvm`), so a row compares solvers at equal "
                 "(C, p). ")
              + "Multi-class: one-vs-one. "
              "Time = wall-clock seconds to train on the full training split: ASVM `fit` (one compiled call, "
              f"median of {meta.get('reps', 3)} after a compiling call, compile time apart; the l=inf row: one call "
              "of the same compiled program) and libsvm `SVC.fit` (median of 3); Online once. SVs and kept samples are summed over one-vs-one pairs (a sample counts once per pair "
              "it belongs to); 'kept' = training-set size at the end (ASVM after Algorithm 2's removals; Online "
              "and libsvm keep everything). ASVM's buffer budget is the largest pair's stream length rounded up to 64, so it never "
              "binds: every removal is Algorithm 2's r >= l rule. 'l=inf' is the same solver and stream without "
              "Step 3's removals (a plain incremental SVM) at its l = 4 row's (C, p). Everything in float64.\n"]
        algs = list(next(iter(results.values()))["summary"])
        for kernel, title in (("linear", "Table 1 (linear kernel)"), ("rbf", "Table 2 (RBF kernel)")):
            rows = [(k, r) for k, r in results.items() if k.split(":")[0] == kernel]
            if not rows:
                continue
            L.append(f"\n## {title}\n")
            L.append("| data set | size ours (paper) | algorithm | C / (C, p) chosen | train % | test % | time s | "
                     "compile s | SVs | kept | paper: C | paper train % | paper test % | paper CPU s |")
            L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
            for key, r in rows:
                k, name = key.split(":")
                s, pap = r["summary"], PAPER[(k, name)]
                for alg in algs:
                    a = s[alg]
                    pp = pap.get(alg) if alg in ("Online", "libsvm") else (pap["ASVM"] if alg == f"ASVM k={ks[0]}" else None)
                    pc = "" if pp is None else (f"{pp[0]}" if k == "linear" else f"({pp[0][0]}, {pp[0][1]})")
                    ptr, pte, pt = ("", "", "") if pp is None else (f"{pp[1]:.2f}", f"{pp[2]:.2f}", f"{pp[3]:.4f}")
                    comp = f"{a['compile'][0]:.2f}" if "compile" in a else ""
                    L.append(f"| {name} | {r['size'][0]}/{r['size'][1]} ({pap['size']}) | {alg} | "
                             f"{fmt_params(k, [tuple(x) for x in a['params']])} | "
                             f"{100 * a['train'][0]:.2f} +- {100 * a['train'][1]:.2f} | "
                             f"{100 * a['test'][0]:.2f} +- {100 * a['test'][1]:.2f} | "
                             f"{a['time'][0]:.4f} +- {a['time'][1]:.4f} | {comp} | {a['svs'][0]:.0f} | "
                             f"{a['kept'][0]:.0f} | {pc} | {ptr} | {pte} | {pt} |")
        L.append("\n## Targets\n")
        L.append("| row | " + " | ".join(f"k={k}: test - libsvm (points)" for k in ks) + " | within 1 point (k="
                 f"{ks[-1]}) | " + " | ".join(f"Online / ASVM k={k} time" for k in ks) + f" | >= 10x (k={ks[-1]}) | "
                 f"k={ks[-1]} l=inf: test - libsvm |")
        L.append("|---|" + "---|" * (2 * len(ks) + 3))
        n_in, n_fast, ratios = 0, 0, []
        for key, r in results.items():
            s = r["summary"]
            lib, onl = s["libsvm"]["test"][0], s["Online"]["time"][0]
            d_ = [100 * (s[f"ASVM k={k}"]["test"][0] - lib) for k in ks]
            rt = [onl / max(s[f"ASVM k={k}"]["time"][0], 1e-9) for k in ks]
            dinf = 100 * (s[f"ASVM k={ks[-1]} l=inf"]["test"][0] - lib)
            n_in += d_[-1] >= -1
            n_fast += rt[-1] >= 10
            ratios.append(rt[-1])
            L.append(f"| {key} | " + " | ".join(f"{v:+.2f}" for v in d_) + f" | {'yes' if d_[-1] >= -1 else 'NO'} | "
                     + " | ".join(f"{v:.1f}" for v in rt) + f" | {'yes' if rt[-1] >= 10 else 'NO'} | {dinf:+.2f} |")
        L.append("\n## Summary (computed from the rows above)\n")
        kept = [r["summary"][f"ASVM k={ks[-1]}"]["kept"][0] / r["summary"]["libsvm"]["kept"][0] for r in results.values()]
        kept1 = [r["summary"][f"ASVM k={ks[0]}"]["kept"][0] / r["summary"]["libsvm"]["kept"][0] for r in results.values()]
        pr = [v["Online"][3] / v["ASVM"][3] for v in PAPER.values()]
        L.append(f"- ASVM at k = {ks[-1]}: test accuracy within 1 point of batch libsvm on {n_in} of {len(results)} "
                 f"rows; >= 10x faster than Online on {n_fast} of {len(results)} (Online / ASVM "
                 f"{min(ratios):.1f}-{max(ratios):.1f}x; the paper's own Online / ASVM CPU-time ratios are "
                 f"{min(pr):.2f}-{max(pr):.2f}x).")
        L.append(f"- ASVM keeps {100 * min(kept1):.0f}-{100 * max(kept1):.0f} % of the samples at k = {ks[0]}, "
                 f"{100 * min(kept):.0f}-{100 * max(kept):.0f} % at k = {ks[-1]} (and SVs <= kept: the removals are "
                 "real, not an artefact of empty rounds).")
        L.append("\n## Notes\n")
        for n in NOTES.values():
            L.append(f"- {n}")
        L.append("- The paper's Table 1 Pima row lists 21 features; Pima has 8.")
        L.append("- Tic-tac-toe's dual optimum is not unique (one-hot features, rank 19 < 27): the SV counts of "
                 "libsvm, Online and ASVM differ there at equal accuracy.")
        L.append("- Paper times are MATLAB on a 2.6 GHz Pentium; ours are not comparable in absolute terms, only "
                 "the ratios between algorithms run here are.")
    if "pilot" in d:
        L += _pilot_md(d["pilot"])
    OUT.mkdir(parents=True, exist_ok=True)
    (path or OUT / "svm_tables.md").write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
