#!/usr/bin/env python3
"""Cross-check `driftguard detect` against public Python references.

- BOCPD: hildensia's `bayesian-changepoint-detection` 0.2.dev1
  (`online_changepoint_detection` with `constant_hazard`), posteriors compared
  to 1e-9 (absolute, probability space) at every step and run length, and the
  MAP run length compared exactly.
- Page-Hinkley: River 0.26 `drift.PageHinkley`, alarms compared exactly.

Usage: crosscheck_detect.py DRIFTGUARD_BINARY WORKDIR
Exits 1 on any mismatch. Run by scripts/ci/20-crosscheck-detect.sh.

Mapping of hildensia's conventions to driftguard's
-------------------------------------------------
- Hazard: `constant_hazard(lam, r) = 1/lam`, so H = 1/lam (`--hazard`).
- R matrix: `R[r, t]` is P(l_t = r | x_1:t) with column 0 the prior
  (R[0, 0] = 1) and column t (1-based) the posterior after the t-th value:
  driftguard's `--posterior` rows with that `t`. Rows r > t of column t are 0.
- `maxes[t]` (0-based loop index t) is `R[:, t].argmax()`, the MAP *before*
  x_t is absorbed (it lags by one); driftguard's `map_run_length` at row t is
  `R[:, t].argmax()`, compared directly from R here (numpy's argmax picks
  the first maximum, i.e. the shortest run, as driftguard does).
- Likelihood parameter vectors: index r holds the statistics of the last r
  values; after `update_theta(x)` index 0 is the prior again (the new run
  holds the prior, not x_t) -- driftguard's convention.
- Student-t: `StudentT(alpha, beta, kappa, mu)` (note the argument order) is
  `--detector bocpd-t --alpha0 alpha --beta0 beta --kappa0 kappa --mu0 mu`;
  its predictive is t(2 alpha, mu, sqrt(beta (kappa + 1) / (alpha kappa))).
- 0.2.dev1 ships no known-variance Gaussian likelihood, so the model A check
  plugs a small class with hildensia's likelihood interface (`pdf`,
  `update_theta`) written here from the textbook conjugate update into
  hildensia's recursion; the recursion, hazard and normalisation under test
  are hildensia's own code.
"""

import csv
import functools
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from bayesian_changepoint_detection.online_changepoint_detection import (
    StudentT,
    constant_hazard,
    online_changepoint_detection,
)
from river import drift

TOL = 1e-9


class GaussianKnownVariance:
    """Known observation variance, N(mu0, var0) prior on the mean, in
    hildensia's likelihood interface (vectors indexed by run length)."""

    def __init__(self, mu0, var0, obs_var):
        self.mu0 = mu0
        self.prec0 = 1.0 / var0
        self.obs_var = obs_var
        self.mu = np.array([mu0])
        self.prec = np.array([self.prec0])

    def pdf(self, x):
        return stats.norm.pdf(x, loc=self.mu, scale=np.sqrt(self.obs_var + 1.0 / self.prec))

    def update_theta(self, x):
        prec = self.prec + 1.0 / self.obs_var
        mu = (self.mu * self.prec + x / self.obs_var) / prec
        self.mu = np.concatenate(([self.mu0], mu))
        self.prec = np.concatenate(([self.prec0], prec))


def write_series(path, xs):
    with open(path, "w") as f:
        f.write("t,x\n")
        for i, x in enumerate(xs):
            f.write(f"{i + 1},{float(x)!r}\n")


def run_driftguard(binary, args):
    t0 = time.perf_counter()
    p = subprocess.run([binary, "detect", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        print(f"driftguard detect {' '.join(args)} failed:\n{p.stderr}")
        sys.exit(1)
    rows = list(csv.DictReader(p.stdout.splitlines()))
    return rows, wall


def read_posterior(path, T):
    post = [dict() for _ in range(T + 1)]
    with open(path) as f:
        for row in csv.DictReader(f):
            post[int(row["t"])][int(row["run_length"])] = float(row["log_prob"])
    return post


def compare_bocpd(name, R, rows, post, T):
    """Largest |P_driftguard - P_hildensia| over all t, l; MAP mismatches."""
    worst = (0.0, 0, 0)
    map_bad = []
    for t in range(1, T + 1):
        ours = post[t]
        if any(l > t for l in ours):
            print(f"{name}: run length beyond t at t={t}")
            return float("inf"), [t]
        for l in range(t + 1):
            p = np.exp(ours[l]) if l in ours else 0.0
            d = abs(p - R[l, t])
            if d > worst[0]:
                worst = (d, t, l)
        want = int(R[: t + 1, t].argmax())
        got = int(rows[t - 1]["map_run_length"])
        if got != want:
            map_bad.append((t, got, want))
    print(
        f"{name}: max |dP| = {worst[0]:.3e} (t={worst[1]}, run length {worst[2]}), "
        f"MAP mismatches: {len(map_bad)}"
    )
    return worst[0], map_bad


def main():
    binary, work = sys.argv[1], Path(sys.argv[2])
    work.mkdir(parents=True, exist_ok=True)
    failures = []

    # ---- BOCPD on a fixed series: mean 0 <-> 3 every 100 steps, unit noise.
    T = 600
    rs = np.random.RandomState(20261213)
    xs = np.array([(3.0 if (i // 100) % 2 else 0.0) for i in range(T)]) + rs.standard_normal(T)
    series = work / "bocpd_series.csv"
    write_series(series, xs)
    lam = 100.0
    hazard = functools.partial(constant_hazard, lam)
    H = repr(1.0 / lam)

    # Model A (known variance).
    mu0, var0, obs_var = 0.0, 4.0, 1.0
    t0 = time.perf_counter()
    R, _ = online_changepoint_detection(xs, hazard, GaussianKnownVariance(mu0, var0, obs_var))
    ref_a_s = (time.perf_counter() - t0) / T
    common_a = ["--input", str(series), "--detector", "bocpd", "--mu0", repr(mu0),
                "--var0", repr(var0), "--obs-var", repr(obs_var), "--hazard", H]
    for prune, strict in (("0", True), ("1e-10", False)):
        post_file = work / f"post_a_{prune}.csv"
        rows, _ = run_driftguard(binary, common_a + ["--prune", prune, "--posterior", str(post_file)])
        worst, map_bad = compare_bocpd(f"bocpd (model A, prune {prune})", R, rows, read_posterior(post_file, T), T)
        if strict and (worst > TOL or map_bad):
            failures.append(f"bocpd model A: max diff {worst:.3e}, MAP mismatches {map_bad[:5]}")

    # Model B (Normal-Gamma / Student-t).
    alpha0, beta0, kappa0, mu0b = 1.0, 1.0, 1.0, 0.0
    t0 = time.perf_counter()
    R, _ = online_changepoint_detection(xs, hazard, StudentT(alpha0, beta0, kappa0, mu0b))
    ref_b_s = (time.perf_counter() - t0) / T
    post_file = work / "post_b.csv"
    rows, _ = run_driftguard(binary, [
        "--input", str(series), "--detector", "bocpd-t", "--mu0", repr(mu0b),
        "--kappa0", repr(kappa0), "--alpha0", repr(alpha0), "--beta0", repr(beta0),
        "--hazard", H, "--prune", "0", "--posterior", str(post_file)])
    worst, map_bad = compare_bocpd("bocpd-t (model B, prune 0)", R, rows, read_posterior(post_file, T), T)
    if worst > TOL or map_bad:
        failures.append(f"bocpd-t: max diff {worst:.3e}, MAP mismatches {map_bad[:5]}")

    # ---- Page-Hinkley: a stream with several shifts up and down.
    rs = np.random.RandomState(7)
    n = 4000
    levels = np.repeat(rs.choice([-2.0, 0.0, 1.0, 3.0], size=n // 250), 250)
    ys = levels + 0.8 * rs.standard_normal(n)
    ph_series = work / "ph_series.csv"
    write_series(ph_series, ys)
    settings = [
        dict(min_instances=30, delta=0.005, threshold=50.0, alpha=1 - 0.0001, mode="both"),
        dict(min_instances=30, delta=0.005, threshold=20.0, alpha=1 - 0.0001, mode="up"),
        dict(min_instances=10, delta=0.05, threshold=15.0, alpha=0.999, mode="down"),
        dict(min_instances=1, delta=0.0, threshold=5.0, alpha=1.0, mode="both"),
    ]
    for s in settings:
        ph = drift.PageHinkley(**s)
        want = []
        for y in ys:
            ph.update(float(y))
            want.append(1 if ph.drift_detected else 0)
        rows, _ = run_driftguard(binary, [
            "--input", str(ph_series), "--detector", "page-hinkley",
            "--min-instances", str(s["min_instances"]), "--delta", repr(s["delta"]),
            "--threshold", repr(s["threshold"]), "--alpha", repr(s["alpha"]), "--mode", s["mode"]])
        got = [int(r["alarm"]) for r in rows]
        bad = [i + 1 for i, (a, b) in enumerate(zip(got, want)) if a != b]
        print(f"page-hinkley {s}: river alarms {sum(want)}, driftguard alarms {sum(got)}, "
              f"rows differing: {len(bad)}")
        if len(got) != len(want) or bad:
            failures.append(f"page-hinkley {s}: rows differ, first {bad[:5]}")
        if sum(want) < 2:
            failures.append(f"page-hinkley {s}: the series does not exercise resets (alarms {sum(want)})")

    # ---- Cost of the Python reference (it keeps a T x T matrix).
    Tt = 2000
    rs = np.random.RandomState(3)
    zs = np.array([(3.0 if (i // 500) % 2 else 0.0) for i in range(Tt)]) + rs.standard_normal(Tt)
    t0 = time.perf_counter()
    online_changepoint_detection(zs, hazard, GaussianKnownVariance(0.0, 4.0, 1.0))
    ref_t_s = (time.perf_counter() - t0) / Tt
    timing = work / "timing_series.csv"
    write_series(timing, zs)
    _, wall = run_driftguard(binary, ["--input", str(timing), "--detector", "bocpd", "--mu0", "0",
                                      "--var0", "4", "--obs-var", "1", "--hazard", H])
    print(f"hildensia reference: {ref_a_s * 1e6:.1f} us/obs (model A, T={T}), "
          f"{ref_b_s * 1e6:.1f} us/obs (Student-t, T={T}), {ref_t_s * 1e6:.1f} us/obs (model A, T={Tt})")
    print(f"driftguard detect (whole process incl. start-up and CSV, T={Tt}): "
          f"{wall / Tt * 1e6:.2f} us/obs")

    if failures:
        print("CROSS-CHECK FAILED:")
        for f in failures:
            print("  " + f)
        sys.exit(1)
    print("cross-check OK")


if __name__ == "__main__":
    main()
