#!/usr/bin/env python3
"""The drive's load-torque spectrum of trial folders at the bar-passing lines and beside them.

Usage: python3 tools/dem-truth/load_spectrum.py [--column load_torque_nm] [--bar-hz 4.11] TRIAL_DIR ...

For each trial folder (drive.csv sampled at a fixed interval), after t = 10 s: Welch's estimate with
1024-sample Hann segments overlapping by half; for each of the first eight harmonics of the bar-passing
frequency (chain speed / bar spacing, 4.11 Hz at 90 rpm) the largest power within one bin of it and the
median power over the 25 bins around it (the local floor), in the estimate's own units (|FFT|², the same
for every folder, so compare folders, not numbers across columns). This is how the README's table of the
DEM twin's and the surrogate's load spectra was made. Needs numpy.
"""
import argparse
import csv
import sys

import numpy as np


def column(folder, name):
    rows = list(csv.DictReader(open(f"{folder}/drive.csv")))
    if not rows or name not in rows[0]:
        sys.exit(f"{folder}/drive.csv: no column `{name}`")
    t = np.array([float(r["t_s"]) for r in rows])
    y = np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])
    keep = (t > 10.0) & np.isfinite(y)
    if keep.sum() < 2048:
        sys.exit(f"{folder}/drive.csv: fewer than 2048 samples of `{name}` after 10 s")
    return t[keep], y[keep]


def welch(y, n=1024):
    w = np.hanning(n)
    segs = [np.abs(np.fft.rfft((y[s : s + n] - y[s : s + n].mean()) * w)) ** 2 for s in range(0, len(y) - n + 1, n // 2)]
    return np.mean(segs, axis=0), len(segs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--column", default="load_torque_nm")
    ap.add_argument("--bar-hz", type=float, default=4.11)
    ap.add_argument("trials", nargs="+")
    a = ap.parse_args()
    for folder in a.trials:
        t, y = column(folder, a.column)
        dt = float(np.median(np.diff(t)))
        p, segs = welch(y)
        f = np.fft.rfftfreq(1024, dt)
        cells = []
        for h in range(1, 9):
            j = int(np.argmin(np.abs(f - a.bar_hz * h)))
            if j + 2 > len(p):
                break
            floor = np.median(p[max(0, j - 12) : j + 13])
            cells.append(f"{a.bar_hz * h:5.1f} Hz {p[j - 1 : j + 2].max():9.3g} / {floor:8.3g}")
        print(f"{folder}: mean {y.mean():.4g}, s.d. {y.std():.4g}, {segs} segments; line / floor: " + "; ".join(cells))


if __name__ == "__main__":
    main()
