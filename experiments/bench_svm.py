"""ASVM speed: digits streamed as one compiled call, per-round latency, streaming vs the exact Online SVM, vmapped grid.

    .venv/bin/python experiments/bench_svm.py

Writes experiments/results/bench_svm.{md,json}. Medians after a warm-up;
compile time (first call minus the steady-state median) reported apart;
every ratio is against a baseline run in the same process.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import time
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA
import jax
import jax.numpy as jnp
import numpy as np
import sklearn
from sklearn.datasets import load_digits, make_classification
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from jaxsal import svm
from jaxsal.svm.online import IncrementalSVM, OnlineSVC

OUT = Path(__file__).resolve().parent / "results"
K_REC = svm.ASVMClassifier().round_size  # the default (recommended) round size


def _timed(fn, reps):
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    med = float(np.median(ts))
    return med, max(first - med, 0.0), [float(t) for t in ts]


def digits(reps=5, online=True):
    """sklearn digits (1797 x 64, 10 classes, 45 pairs), standardised: ASVMClassifier.fit at k = 1 and k = K_REC
    (defaults otherwise), against batch SVC and the exact Online SVM on the same data."""
    X, y = load_digits(return_X_y=True)
    X = StandardScaler().fit_transform(X)
    out = {"n": int(X.shape[0]), "d": int(X.shape[1]), "pairs": 45}
    for k in (1, K_REC):
        clf = svm.ASVMClassifier(round_size=k)
        med, comp, ts = _timed(lambda clf=clf: jax.block_until_ready(clf.fit(X, y).states_), reps)
        out[f"asvm_k{k}"] = dict(median_s=med, compile_s=comp, times=ts, train_acc=clf.score(X, y),
                                 kept=int(clf.n_kept_.sum()), svs=int(clf.n_support_.sum()),
                                 params=clf.get_params())
        print("digits", k, out[f"asvm_k{k}"], flush=True)
    gamma = svm.ASVMClassifier().fit(X[:10], y[:10])._gamma  # "scale" as the estimator computes it
    med, _, ts = _timed(lambda: SVC(C=1.0, gamma="scale").fit(X, y), reps)
    ref = SVC(C=1.0, gamma="scale").fit(X, y)
    out["svc"] = dict(median_s=med, times=ts, train_acc=float(ref.score(X, y)), gamma=gamma)
    if online:
        t0 = time.perf_counter()
        onl = OnlineSVC(C=1.0, kernel="rbf", gamma=1.0 / (X.shape[1] * X.var())).fit(X, y)
        out["online"] = dict(time_s=time.perf_counter() - t0, train_acc=onl.score(X, y))
    print("digits", out["svc"], out.get("online"), flush=True)
    # partial_fit: 9 calls of 200 samples, each one compiled call (one compilation for all: same bucketed shapes)
    whole = svm.ASVMClassifier(round_size=K_REC).fit(X, y)
    clf = svm.ASVMClassifier(round_size=K_REC, gamma=whole._gamma)  # "scale" would use the first piece's X
    ts = []
    for i in range(0, X.shape[0], 200):
        t0 = time.perf_counter()
        jax.block_until_ready(clf.partial_fit(X[i:i + 200], y[i:i + 200], classes=np.unique(y)).states_)
        ts.append(time.perf_counter() - t0)
    out["partial_fit"] = dict(calls=len(ts), first_s=ts[0], median_rest_s=float(np.median(ts[1:])),
                              total_s=float(np.sum(ts)), same_predictions=bool(np.all(clf.predict(X) == whole.predict(X))),
                              max_abs_dec_diff=float(np.max(np.abs(clf.decision_function(X) - whole.decision_function(X)))))
    print("digits partial_fit", out["partial_fit"], flush=True)
    return out


def liver_pieces():
    """Issue 13's defect-1 evidence: BUPA liver, default_rng(1002) permutation, 250 train / 95 test, linear,
    C = 10, budget 256, l = 20: one fit vs 25 partial_fit calls of 10 samples (must be equal)."""
    uci = Path(__file__).resolve().parents[2] / "shared" / "data" / "uci"
    a = np.loadtxt(uci / "liver-disorders/bupa.data", delimiter=",")
    X, y = a[:, :6], a[:, 6].astype(int)
    perm = np.random.default_rng(1002).permutation(len(y))
    Xtr, ytr, Xte, yte = X[perm[:250]], y[perm[:250]], X[perm[250:345]], y[perm[250:345]]
    mu, sd = Xtr.mean(0), Xtr.std(0)
    Xtr, Xte = (Xtr - mu) / sd, (Xte - mu) / sd
    out = []
    for k in (1, K_REC):
        kw = dict(kernel="linear", C=10.0, budget=256, l=20, round_size=k)
        whole = svm.ASVMClassifier(**kw).fit(Xtr, ytr)
        parts = svm.ASVMClassifier(**kw)
        for i in range(0, 250, 10):
            parts.partial_fit(Xtr[i:i + 10], ytr[i:i + 10], classes=[1, 2])
        out.append(dict(k=k, fit_test=whole.score(Xte, yte), pieces_test=parts.score(Xte, yte),
                        fit_kept=int(whole.n_kept_.sum()), pieces_kept=int(parts.n_kept_.sum()),
                        fit_svs=int(whole.n_support_.sum())))
        print("liver pieces", out[-1], flush=True)
    return out


def _params(C, g, l=4.0, tol=1e-3):
    return svm.SVMParams(C=jnp.float32(C), gamma=jnp.float32(g), l=jnp.float32(l), tol=jnp.float32(tol))


def latency(B, d, k, n_iter, early_exit, n_rounds, rng, n_query=0):
    """Per-round latency of round (add k, SMO, Steps 1/3) [+ decision on n_query points]."""
    X, y = make_classification(k * (n_rounds + 50), d, n_informative=min(d, 10), flip_y=0.05,
                               random_state=int(rng.integers(1 << 30)))
    X = (X / np.sqrt(d)).astype(np.float32)
    y = np.where(y > 0, 1.0, -1.0).astype(np.float32)
    p = _params(10.0, 1.0)
    Q = jnp.asarray(rng.normal(size=(max(n_query, 1), d)).astype(np.float32) / np.sqrt(d))

    @functools.partial(jax.jit, donate_argnums=(0,))
    def step(s, Xb, yb):
        s = svm.round(s, Xb, yb, p, kernel="rbf", n_iter=n_iter, early_exit=early_exit)
        f = svm.decision_function(s, p, Q, kernel="rbf") if n_query else s.rho
        return s, f

    batches = [(jnp.asarray(X[i * k:(i + 1) * k]), jnp.asarray(y[i * k:(i + 1) * k])) for i in range(n_rounds + 50)]
    s = svm.init(B, d)
    t0 = time.perf_counter()
    s, f = step(s, *batches[0])
    jax.block_until_ready(f)
    t_first = time.perf_counter() - t0
    ts = []
    for i in range(1, n_rounds + 50):
        t0 = time.perf_counter()
        s, f = step(s, *batches[i])
        jax.block_until_ready((s.alpha, f))
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts[49:]) * 1e3  # drop warm-up rounds (buffer filling)
    med = float(np.median(ts))
    return dict(B=B, d=d, k=k, n_iter=n_iter, early_exit=early_exit, n_query=n_query,
                median_ms=med, p99_ms=float(np.percentile(ts, 99)), compile_s=t_first - med / 1e3,
                active=int(s.active.sum()), rounds=len(ts))


def streaming(n, d, C, gamma, seed, k, reps=3):
    """Stream n samples, binary RBF: ASVM (one jitted scan, k per round) vs exact Online vs libsvm refits."""
    X, y = make_classification(n + 400, d, n_informative=min(d, 8), flip_y=0.05, random_state=seed)
    X = ((X - X.mean(0)) / X.std(0)).astype(np.float32)
    y = np.where(y > 0, 1.0, -1.0).astype(np.float32)
    Xtr, ytr, Xte, yte = X[:n], y[:n], X[n:], y[n:]
    clf = svm.ASVMClassifier(kernel="rbf", C=C, gamma=gamma, budget=-(-n // 32) * 32, round_size=k)
    med, comp, _ = _timed(lambda: jax.block_until_ready(clf.fit(Xtr, ytr).states_), reps)
    t0 = time.perf_counter()
    m = IncrementalSVM(C=C, kernel="rbf", gamma=gamma).fit(Xtr.astype(np.float64), ytr)
    t_onl = time.perf_counter() - t0
    t0 = time.perf_counter()
    for t in range(2, n + 1, k):  # libsvm refit after every round
        if np.unique(ytr[:t]).size == 2:
            ref = SVC(kernel="rbf", C=C, gamma=gamma).fit(Xtr[:t], ytr[:t])
    t_refit = time.perf_counter() - t0
    return dict(n=n, d=d, C=C, gamma=gamma, k=k, asvm_s=med, asvm_compile_s=comp, online_s=t_onl,
                libsvm_refit_s=t_refit, acc_asvm=clf.score(Xte, yte),
                acc_online=float(np.mean(np.sign(m.decision_function(Xte)) == yte)),
                acc_libsvm=float(ref.score(Xte, yte)), kept_asvm=int(clf.n_kept_[0]), sv_asvm=int(clf.n_support_[0]),
                sv_online=m.n_support, speedup_vs_online=t_onl / med, speedup_vs_refit=t_refit / med)


def grid(n, d, rng, k=K_REC):
    """16 (C, p) configurations x 1 pair: one vmapped stream_pairs call vs 16 separate jitted calls."""
    X, y = make_classification(n, d, n_informative=min(d, 8), flip_y=0.05, random_state=int(rng.integers(1 << 30)))
    X = ((X - X.mean(0)) / X.std(0)).astype(np.float32)
    Cs, ps = np.meshgrid([1.0, 10.0, 20.0, 100.0], [0.01, 0.025, 0.05, 0.1])
    P = svm.SVMParams(C=jnp.asarray(Cs.ravel(), jnp.float32), gamma=jnp.asarray(ps.ravel(), jnp.float32),
                      l=jnp.full(16, 4.0, jnp.float32), tol=jnp.full(16, 1e-3, jnp.float32))
    B = -(-n // 32) * 32
    Xs, ys, ms, (Xp, yp, npd) = svm.pair_rounds(X, y, [(1, 0)], k)
    mp = np.arange(k)[None, :] < npd[:, None]
    s0 = jax.tree.map(lambda a: a[None], svm.init(B, d))

    def one(p):
        return svm.stream_pairs(s0, Xs, ys, ms, Xp, yp, mp, p, kernel="rbf", n_iter=1000, final_iter=2000,
                                round_size=k, early_exit=True)[1].alpha

    single, vm = jax.jit(one), jax.jit(jax.vmap(one))
    tv, cv, _ = _timed(lambda: jax.block_until_ready(vm(P)), 3)
    ts, cs, _ = _timed(lambda: [jax.block_until_ready(single(jax.tree.map(lambda a, i=i: a[i], P))) for i in range(16)], 3)
    return dict(n=n, d=d, B=B, k=k, vmapped_s=tv, separate_s=ts, ratio=ts / tv, compile_vmapped_s=cv,
                compile_single_s=cs, single_compiles=single._cache_size())


def main():
    rng = np.random.default_rng(0)
    meta = dict(cpu=_machine.cpu(), node=platform.node(), cores=len(os.sched_getaffinity(0)),
                python=platform.python_version(), jax=jax.__version__, numpy=np.__version__,
                sklearn=sklearn.__version__, backend=jax.default_backend(), load_avg_start=list(os.getloadavg()))
    print(meta, flush=True)
    dg = digits()
    lp = liver_pieces()
    lat = []
    for B in (64, 256):
        for k, n_iter, ee in ((1, 20, False), (1, 1000, True), (16, 1000, True)):
            r = latency(B, 16, k, n_iter, ee, 300, rng)
            lat.append(r)
            print(r, flush=True)
    tracker = latency(64, 272, 12, 50, False, 200, rng, 256)
    print(tracker, flush=True)
    st = [streaming(600, 16, 10.0, 0.05, 123, k) for k in (1, K_REC)]
    print(st, flush=True)
    gr = grid(400, 16, rng)
    print(gr, flush=True)
    meta["load_avg_end"] = list(os.getloadavg())
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "bench_svm.json").write_text(json.dumps(dict(meta=meta, digits=dg, latency=lat, tracker=tracker,
                                                        streaming=st, grid=gr, liver_pieces=lp), indent=1))
    write_md(meta, dg, lat, tracker, st, gr, lp)


def write_md(meta, dg, lat, tracker, st, gr, lp):
    L = ["# ASVM benchmarks\n",
         f"Machine: {meta['cpu']} ({meta['node']}), {meta['cores']} cores, JAX {meta['jax']} ({meta['backend']}), "
         f"NumPy {meta['numpy']}, scikit-learn {meta['sklearn']}, Python {meta['python']}. "
         f"Load average {meta['load_avg_start'][0]:.1f} at the start, {meta['load_avg_end'][0]:.1f} at the end "
         "(1-minute): the cores are shared with other jobs, which inflates times and p99s and adds noise. "
         "Medians after warm-up; compile time (first call minus the median) apart. "
         "`python experiments/bench_svm.py`.\n",
         "## sklearn digits streamed (issue 13 target: <= 2 s)\n",
         f"{dg['n']} x {dg['d']}, 10 classes ({dg['pairs']} one-vs-one pairs), standardised. "
         "`ASVMClassifier(round_size=k).fit(X, y)` with every other argument at its default (RBF, C = 1, gamma = "
         "'scale', budget 256, l = 4, rounds retrained to tol 1e-3, float32): one compiled call "
         "(`lax.scan` over each pair's rounds inside a `vmap` over the 45 pairs). Baselines in the same run: "
         "batch libsvm `SVC().fit` and the exact Online SVM (Cauwenberghs-Poggio, NumPy) at the same C and gamma. "
         "(Before issue 13: 18.5 s, per the issue.)\n",
         "| fit | median s | compile s | train acc | kept / SVs (summed over pairs) |", "|---|---|---|---|---|"]
    for k in (1, K_REC):
        a = dg[f"asvm_k{k}"]
        L.append(f"| ASVM k = {k}{' (paper)' if k == 1 else ' (default)'} | {a['median_s']:.3f} | {a['compile_s']:.1f} | "
                 f"{100 * a['train_acc']:.2f} | {a['kept']} / {a['svs']} |")
    L.append(f"| libsvm batch SVC | {dg['svc']['median_s']:.3f} | | {100 * dg['svc']['train_acc']:.2f} | |")
    if "online" in dg:
        L.append(f"| exact Online | {dg['online']['time_s']:.2f} (once) | | {100 * dg['online']['train_acc']:.2f} | |")
        L.append("")
        L.append(f"Online / ASVM: {dg['online']['time_s'] / dg['asvm_k1']['median_s']:.1f}x at k = 1, "
                 f"{dg['online']['time_s'] / dg[f'asvm_k{K_REC}']['median_s']:.1f}x at k = {K_REC}.")
    pf = dg["partial_fit"]
    L += ["", f"`partial_fit` (k = {K_REC}): digits in {pf['calls']} calls of 200 samples, each one compiled call: "
          f"first (compiling) call {pf['first_s']:.2f} s, then median {pf['median_rest_s']:.3f} s per call, "
          f"{pf['total_s']:.2f} s in all; predictions equal to one `fit`'s: {pf['same_predictions']} (max "
          f"|decision difference| {pf['max_abs_dec_diff']:.1e}).", "",
          "## Pieces = whole (issue 13, defect 1)\n",
          "BUPA liver, `default_rng(1002)` permutation, first 250 train / next 95 test, standardised on the training "
          "part; `ASVMClassifier(kernel='linear', C=10, budget=256, l=20, round_size=k)`: one `fit` vs 25 "
          "`partial_fit` calls of 10 samples. (Before the fix, at k = 1: 70.5 % vs 62.1 % test, per the issue.)\n",
          "| k | fit test % | pieces test % | fit kept | pieces kept | fit SVs |", "|---|---|---|---|---|---|"]
    for r in lp:
        L.append(f"| {r['k']} | {100 * r['fit_test']:.2f} | {100 * r['pieces_test']:.2f} | {r['fit_kept']} | "
                 f"{r['pieces_kept']} | {r['fit_svs']} |")
    L += ["", "## Per-round latency (one Algorithm 2 round: add k samples, SMO, Steps 1/3), RBF, d = 16\n",
          "Synthetic 2-class stream, C = 10; the first 50 rounds (buffer filling) are dropped. fixed = exactly n_iter "
          "SMO pair updates (the tracker's fixed-cost mode); early exit = stop at the KKT tolerance 1e-3 (cap n_iter).\n",
          "| B | k | SMO | median ms | p99 ms | compile s | active at end |", "|---|---|---|---|---|---|---|"]
    for r in lat:
        mode = f"fixed {r['n_iter']}" if not r["early_exit"] else f"early exit (cap {r['n_iter']})"
        L.append(f"| {r['B']} | {r['k']} | {mode} | {r['median_ms']:.3f} | {r['p99_ms']:.3f} | {r['compile_s']:.2f} | "
                 f"{r['active']} |")
    t = tracker
    L += ["", f"Tracker-shaped round: B = {t['B']}, d = {t['d']}, k = {t['k']} new samples, {t['n_iter']} fixed SMO "
          f"updates, then the decision function on {t['n_query']} particles: median {t['median_ms']:.3f} ms, "
          f"p99 {t['p99_ms']:.3f} ms (compile {t['compile_s']:.2f} s).", ""]
    L += ["## Streaming a binary training set\n",
          "RBF, synthetic 2-class data, standardised; ASVMClassifier (float32, k samples per round, retrained to tol, "
          "l = 4, budget never binding); Online: exact Cauwenberghs-Poggio (NumPy, float64), one sample at a time; "
          "libsvm refit: `SVC.fit` on the samples seen so far after every round.\n",
          "| n | d | C | p | k | ASVM s | compile s | Online s | libsvm refit s | Online / ASVM | refit / ASVM | "
          "test acc ASVM / Online / libsvm | kept / SVs ASVM | SVs Online |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in st:
        L.append(f"| {r['n']} | {r['d']} | {r['C']:g} | {r['gamma']:g} | {r['k']} | {r['asvm_s']:.3f} | "
                 f"{r['asvm_compile_s']:.2f} | {r['online_s']:.3f} | {r['libsvm_refit_s']:.3f} | "
                 f"{r['speedup_vs_online']:.1f}x | {r['speedup_vs_refit']:.1f}x | {100 * r['acc_asvm']:.1f} / "
                 f"{100 * r['acc_online']:.1f} / {100 * r['acc_libsvm']:.1f} | {r['kept_asvm']} / {r['sv_asvm']} | "
                 f"{r['sv_online']} |")
    g = gr
    L += ["", "## Hyperparameter grid: 16 (C, p) pairs\n",
          f"Stream of n = {g['n']}, d = {g['d']}, B = {g['B']}, k = {g['k']}, retrained to tol: `stream_pairs` vmapped "
          "over the 16 configurations (one call) vs 16 calls of the same jitted function.\n",
          "| one vmapped call s | 16 separate jitted calls s | separate / vmapped | compile vmapped s | "
          "compile single s | single-run compilations |", "|---|---|---|---|---|---|",
          f"| {g['vmapped_s']:.3f} | {g['separate_s']:.3f} | {g['ratio']:.2f}x | {g['compile_vmapped_s']:.2f} | "
          f"{g['compile_single_s']:.2f} | {g['single_compiles']} |", ""]
    (OUT / "bench_svm.md").write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
