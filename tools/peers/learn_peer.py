"""Peer figures for `cargo bench -p host --bench learn`, on the data the bench wrote.

Usage: learn_peer.py DIR. DIR holds
  gmm.bin   f64 little-endian, row-major samples (n x 10, standardised as the fit sees them)
  gmm.json  {"n", "d", "weights", "means", "covariances", "reg_covar", "iterations", "repeats"}
  dtw.bin   two sequences, f64 row-major, (n_a + n_b) x dim
  dtw.json  {"n_a", "n_b", "dim", "band", "repeats"}

Prints `key value` lines:
  em_iter_s        scikit-learn GaussianMixture seconds per EM iteration (median of
                   repeats of [fit(max_iter = 1 + iterations) - fit(max_iter = 1)] / iterations,
                   both from the same weights_init/means_init/precisions_init)
  em_final_ll      score(X) after 1 + iterations iterations
  dtw_path_s       dtaidistance warping_paths_fast + best_path, seconds (median)
  dtw_distance_s   dtaidistance dtw_ndim.distance(use_c=True), seconds (median)
  dtw_cost         the DTW distance
  dtw_path_len     length of dtaidistance's best path
Exits 3 with "peer NOT RUN: ..." on stderr when a package is missing.
"""
import json
import os
import sys
import time
import warnings

try:
    import numpy as np
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture
    from dtaidistance import dtw, dtw_ndim
except ImportError as e:
    print(f"peer NOT RUN: {e} (pip install scikit-learn dtaidistance)", file=sys.stderr)
    sys.exit(3)

d = sys.argv[1]
cfg = json.load(open(os.path.join(d, "gmm.json")))
X = np.fromfile(os.path.join(d, "gmm.bin"), dtype="<f8").reshape(cfg["n"], cfg["d"])
weights = np.array(cfg["weights"])
means = np.array(cfg["means"])
precisions = np.linalg.inv(np.array(cfg["covariances"]))


def fit(max_iter):
    gm = GaussianMixture(
        n_components=len(weights),
        covariance_type="full",
        tol=0.0,  # never "converged": exactly max_iter iterations
        reg_covar=cfg["reg_covar"],
        max_iter=max_iter,
        init_params="random_from_data",  # cheap; overridden by the *_init below
        weights_init=weights,
        means_init=means,
        precisions_init=precisions,
        random_state=0,
    )
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm.fit(X)
    return time.perf_counter() - t, gm


n_iter = cfg["iterations"]
per_iter = []
for _ in range(cfg["repeats"]):
    t1, _ = fit(1)
    tn, gm = fit(1 + n_iter)
    per_iter.append((tn - t1) / n_iter)
print("em_iter_s", float(np.median(per_iter)))
print("em_final_ll", repr(float(gm.score(X))))

dc = json.load(open(os.path.join(d, "dtw.json")))
S = np.fromfile(os.path.join(d, "dtw.bin"), dtype="<f8").reshape(dc["n_a"] + dc["n_b"], dc["dim"])
a, b = np.ascontiguousarray(S[: dc["n_a"]]), np.ascontiguousarray(S[dc["n_a"] :])
# dtaidistance's window w admits |i - j| < w; the bench's band admits |i - j| <= band.
window = dc["band"] + 1
times, dist_times = [], []
for _ in range(dc["repeats"]):
    t = time.perf_counter()
    cost, paths = dtw_ndim.warping_paths_fast(a, b, window=window)
    path = dtw.best_path(paths)
    times.append(time.perf_counter() - t)
    t = time.perf_counter()
    dtw_ndim.distance(a, b, window=window, use_c=True)
    dist_times.append(time.perf_counter() - t)
print("dtw_path_s", float(np.median(times)))
print("dtw_distance_s", float(np.median(dist_times)))
print("dtw_cost", repr(float(cost)))
print("dtw_path_len", len(path))
