#!/usr/bin/env python3
"""Paired and unpaired comparison of evaluations on the same episodes (standard library only).

  deploy/paired.py A[+A2+...] B [METRIC]

A and B are evaluation directories written by `eval` with the same --seed and --episodes, so
episode i is the same episode in each. Several A directories joined by '+' (e.g. one per
training seed) are averaged per episode first. Prints, for METRIC (default: return), each
side's mean ± 95% CI (pooled over the A directories' episodes), and the paired difference
A − B: mean ± 1.96·sd/√n over the episodes, and how many episodes A wins.
"""
import csv
import math
import sys


def column(directory, metric):
    with open(f"{directory}/episodes.csv", newline="") as f:
        return [float(row[metric]) for row in csv.DictReader(f)]


def mean_ci(values):
    n = len(values)
    mean = sum(values) / n
    var = sum((v - mean) ** 2 for v in values) / (n - 1) if n > 1 else 0.0
    return mean, 1.96 * math.sqrt(var / n)


def main(argv):
    if len(argv) not in (3, 4):
        sys.exit(__doc__.strip())
    a_dirs, b_dir = argv[1].split("+"), argv[2]
    metric = argv[3] if len(argv) == 4 else "return"
    a_runs = [column(d, metric) for d in a_dirs]
    b = column(b_dir, metric)
    for d, a in zip(a_dirs, a_runs):
        if len(a) != len(b):
            sys.exit(f"paired.py: {d} has {len(a)} episodes, {b_dir} has {len(b)}")
    a_mean = [sum(vals) / len(vals) for vals in zip(*a_runs)]
    pooled = [v for a in a_runs for v in a]
    diff = [x - y for x, y in zip(a_mean, b)]
    wins = sum(d > 0 for d in diff)
    for label, values in (("A", pooled), ("B", b)):
        m, ci = mean_ci(values)
        print(f"{label}: {metric} {m:.3f} ± {ci:.3f}  [{m - ci:.3f}, {m + ci:.3f}]  ({len(values)} episodes)")
    m, ci = mean_ci(diff)
    print(f"A − B paired: {m:+.3f} ± {ci:.3f} over {len(diff)} episodes; A wins {wins}")


if __name__ == "__main__":
    main(sys.argv)
