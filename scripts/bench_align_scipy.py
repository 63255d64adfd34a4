#!/usr/bin/env python3
"""The lag search of rig's analysis (hil/src/analysis/align.rs) in NumPy/SciPy, for the
comparison printed by `cargo bench -p rig-hil --bench align`.

Usage: bench_align_scipy.py DATA N WHEELS MAX_LAG STEP_S

DATA holds WHEELS pairs of float64 arrays of N samples each, little-endian, in the order
measured 1, simulated 1, measured 2, ... The same computation as rig's `find_lags`: per wheel
the mean-removed cross-correlation by FFT (scipy.signal.correlate, method="fft"), normalised
per lag by the norms of the overlapping samples, its peak within +-MAX_LAG ticks refined by a
parabola through three points; then the peak of the mean correlation (the overall lag).
Loading and one warm-up run are outside the timed part; prints one JSON line with the time of
one run in ms and the lags in s.
"""
import json
import sys
import time

import numpy as np
from scipy.signal import correlate


def correlation(m, s, max_lag):
    n = len(m)
    a = m - m.mean()
    b = s - s.mean()
    # full[k] = sum_l a[l] * b[l - lag] with lag = k - (n - 1): positive lag = m lags s.
    full = correlate(a, b, mode="full", method="fft")
    mid = n - 1
    raw = full[mid - max_lag: mid + max_lag + 1]
    pa = np.concatenate(([0.0], np.cumsum(a * a)))
    pb = np.concatenate(([0.0], np.cumsum(b * b)))
    lags = np.arange(-max_lag, max_lag + 1)
    l = np.abs(lags)
    energy_a = np.where(lags >= 0, pa[n] - pa[l], pa[n - l])
    energy_b = np.where(lags >= 0, pb[n - l], pb[n] - pb[l])
    return raw / np.sqrt(energy_a * energy_b)


def peak(c, max_lag, step_s):
    best = int(np.argmax(c))
    y0, ym, yp = c[best], c[best - 1], c[best + 1]
    curvature = ym - 2.0 * y0 + yp
    delta = 0.0 if curvature >= 0 else float(np.clip(0.5 * (ym - yp) / curvature, -0.5, 0.5))
    return (best - max_lag + delta) * step_s


def find_lags(pairs, max_lag, step_s):
    cs = [correlation(m, s, max_lag) for m, s in pairs]
    lags = [peak(c, max_lag, step_s) for c in cs]
    overall = peak(sum(cs) / len(cs), max_lag, step_s)
    return lags, overall


def main():
    path, n, wheels, max_lag, step_s = sys.argv[1:6]
    n, wheels, max_lag, step_s = int(n), int(wheels), int(max_lag), float(step_s)
    data = np.fromfile(path, dtype="<f8").reshape(2 * wheels, n)
    pairs = [(data[2 * k], data[2 * k + 1]) for k in range(wheels)]
    find_lags(pairs, max_lag, step_s)
    start = time.perf_counter()
    lags, overall = find_lags(pairs, max_lag, step_s)
    ms = 1e3 * (time.perf_counter() - start)
    print(json.dumps({"ms": ms, "lags_s": lags, "overall_s": overall}))


if __name__ == "__main__":
    main()
