#!/usr/bin/env python3
"""Per-seed merge and paired comparison of `agdrp evaluate --json` / `agdrp experiment` outputs.

The tables of docs/RESULTS.md that span several evaluation runs (more seeds added later, other
training seeds) are made with this script from the files under docs/results/.

    scripts/paired.py LABEL=FILE[:ROW] ... [-- A,B ...]

FILE is an `agdrp evaluate --json` output, or an experiment's summary.json, in which case ROW
names its row (`rows[].label`; default LABEL). Several FILEs under one LABEL are merged by seed
(a seed given twice must agree). Prints, per LABEL, the mean over seeds ± the 95% Student-t
half-width of AoI and vehicle travel time, the arrival rate and how many seeds brought every CV
home (also as Markdown rows, with the mean reward per step); then, per pair A,B, the mean
per-seed difference A − B of vehicle travel time ± its 95% half-width over the seeds both
have, and on how many A is lower.
"""
import json
import math
import sys
from statistics import mean, stdev

# Two-sided 95% Student-t quantiles for 1..30 degrees of freedom; past 30 the Cornish-Fisher
# expansion around the normal quantile (within 1e-3). The same as `t95` in src/sim/runner.rs.
T95 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
       2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
       2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def t95(df):
    if df <= len(T95):
        return T95[df - 1]
    z = 1.959963984540054
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df * df)


TT = "mean_vehicle_travel_time_s"


def half_width(xs):
    n = len(xs)
    if n < 2:
        return float("nan")
    return t95(n - 1) * stdev(xs) / math.sqrt(n)


def per_seed(path, row):
    with open(path) as f:
        d = json.load(f)
    if "rows" in d:
        rows = [r for r in d["rows"] if r["label"] == row]
        if not rows:
            sys.exit(f"{path}: no row labelled {row!r} (have: {[r['label'] for r in d['rows']]})")
        return rows[0]["per_seed"]
    if "per_seed" not in d:
        sys.exit(f"{path}: neither an evaluate --json output nor an experiment summary")
    return d["per_seed"]


def main(argv):
    sep = argv.index("--") if "--" in argv else len(argv)
    sources, pairs = argv[:sep], argv[sep + 1:]
    if not sources:
        sys.exit(__doc__)
    data = {}
    for s in sources:
        label, eq, spec = s.partition("=")
        if not eq:
            sys.exit(f"{s!r}: expected LABEL=FILE[:ROW]")
        path, _, row = spec.partition(":")
        seeds = data.setdefault(label, {})
        for p in per_seed(path, row or label):
            old = seeds.get(p["seed"])
            if old is not None and old[TT] != p[TT]:
                sys.exit(f"{label}: seed {p['seed']} differs between files")
            seeds[p["seed"]] = p
    md = []
    print(f"{'policy':34s}  n  AoI (slots)     vehicle TT (s)      arrived %  all home")
    for label, seeds in data.items():
        ks = sorted(seeds)
        aoi = [seeds[k]["mean_aoi_slots"] for k in ks]
        tt = [seeds[k][TT] for k in ks]
        arrived = sum(seeds[k]["arrived"] for k in ks) / sum(seeds[k]["vehicles"] for k in ks)
        home = sum(seeds[k]["arrived"] == seeds[k]["vehicles"] for k in ks)
        reward = [seeds[k]["mean_reward"] for k in ks]
        print(f"{label:34s} {len(ks):2d}  {mean(aoi):6.2f} ± {half_width(aoi):5.2f}  "
              f"{mean(tt):8.2f} ± {half_width(tt):7.2f}  {100 * arrived:7.1f}  {home}/{len(ks)}")
        md.append(f"| `{label}` | {mean(aoi):.2f} ± {half_width(aoi):.2f} | "
                  f"{mean(tt):.2f} ± {half_width(tt):.2f} | {100 * arrived:.1f} | "
                  f"{home} of {len(ks)} | {mean(reward):.4f} ± {half_width(reward):.4f} |")
    for pair in pairs:
        a, _, b = pair.partition(",")
        if a not in data or b not in data:
            sys.exit(f"{pair!r}: both sides must be labels given before --")
        common = sorted(set(data[a]) & set(data[b]))
        diffs = [data[a][k][TT] - data[b][k][TT] for k in common]
        base = mean(data[b][k][TT] for k in common)
        lower = sum(x < 0 for x in diffs)
        print(f"{a} − {b}: {mean(diffs):+.2f} ± {half_width(diffs):.2f} s "
              f"({100 * mean(diffs) / base:+.1f}%), lower on {lower} of {len(common)}")
    print()
    print("\n".join(md))


if __name__ == "__main__":
    main(sys.argv[1:])
