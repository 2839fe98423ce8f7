"""Peer timing for `cargo bench -p shared`: the Python `gmr` package on the same
mixture and inputs. Prints `single_ns`, `batch_ns` (ns per sample) and the largest
difference from the textbook f64 outputs the bench passed in."""
import json
import sys
import time

import numpy as np
from gmr import GMM

data = json.load(open(sys.argv[1]))
gmm = GMM(
    n_components=len(data["weights"]),
    priors=np.array(data["weights"]),
    means=np.array(data["means"]),
    covariances=np.array(data["covariances"]),
)
X = np.array(data["inputs"])
idx = np.arange(6)
gmm.predict(idx, X[:1])  # warm-up

n = 200
t = time.perf_counter()
for i in range(n):
    gmm.predict(idx, X[i : i + 1])
print("single_ns", (time.perf_counter() - t) / n * 1e9)

t = time.perf_counter()
Y = gmm.predict(idx, X)
print("batch_ns", (time.perf_counter() - t) / len(X) * 1e9)
print("max_abs_diff_vs_textbook", float(np.max(np.abs(Y - np.array(data["reference"])))))
