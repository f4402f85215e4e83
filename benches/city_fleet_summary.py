#!/usr/bin/env python3
"""One line of JSON per benches/city-fleet run.

    benches/city_fleet_summary.py PLAN DIR WALL_S

DIR holds loadgen.json (`agdrp loadgen --json`) and cell-<i>.prom (each cell's /metrics at the
end). Prints: the fleet's arrivals, mean vehicle travel time (its own model time, as `agdrp
simulate` computes it) and mean AoI, the server's mean trip time, handovers followed and
failed with the loadgen's handover latency (redirect heard → Resume answered), next-hop
latency, errors; per cell its slots, slot overruns, vehicles handed out and in, and the
handover latency p50/p99 the targets observed (agdrp_handover_seconds, linear in a bucket).
"""
import glob
import json
import os
import re
import sys


def scrape(path):
    m = {}
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        k, v = line.rsplit(" ", 1)
        m[k] = float(v)
    return m


def quantile(buckets, p):
    edges = sorted(buckets)
    n = buckets.get(float("inf"), 0)
    lo, below = 0.0, 0.0
    for le in edges:
        c = buckets[le]
        if n and c >= p * n:
            if le == float("inf"):
                return None
            return 1e3 * (lo + (p * n - below) / max(c - below, 1e-9) * (le - lo))
        lo, below = le, c
    return None


def main():
    plan, d, wall = sys.argv[1], sys.argv[2], float(sys.argv[3])
    lg = json.load(open(os.path.join(d, "loadgen.json")))
    cells, buckets = [], {}
    for path in sorted(glob.glob(os.path.join(d, "cell-*.prom")),
                       key=lambda p: int(re.findall(r"cell-(\d+)", p)[0])):
        m = scrape(path)
        ho = lambda direction, outcome: m.get(
            f'agdrp_handovers_total{{direction="{direction}",outcome="{outcome}"}}', 0)
        cells.append({
            "cell": int(re.findall(r"cell-(\d+)", path)[0]),
            "slots": m.get("agdrp_slot_duration_seconds_count", 0),
            "slot_overruns": m.get("agdrp_slot_overruns_total", 0),
            "handed_out": ho("out", "ok"),
            "handed_in": ho("in", "ok"),
            "handovers_not_done": sum(v for k, v in m.items()
                                      if k.startswith("agdrp_handovers_total") and 'outcome="ok"' not in k),
        })
        for k, v in m.items():
            if k.startswith("agdrp_handover_seconds_bucket"):
                le = k.split('le="')[1].split('"')[0]
                le = float("inf") if le == "+Inf" else float(le)
                buckets[le] = buckets.get(le, 0) + v
    lat = lg.get("latency", {})
    print(json.dumps({
        "plan": plan,
        "cells": len(cells),
        "wall_s": wall,
        "vehicles": lg["vehicles"],
        "arrived": lg["arrived"],
        "server_arrived": lg["server_arrived"],
        "mean_vehicle_travel_time_s": lg["mean_vehicle_travel_time_s"],
        "mean_aoi_slots": lg["mean_aoi_slots"],
        "server_mean_travel_time_s": lg["server_mean_travel_time_s"],
        "slots": lg["slots"],
        "slots_skipped": lg["slots_skipped"],
        "handovers": lg["handovers"],
        "handovers_failed": lg["handovers_failed"],
        "loadgen_handover_ms": lat.get("handover"),
        "target_handover_p50_ms": quantile(buckets, 0.5),
        "target_handover_p99_ms": quantile(buckets, 0.99),
        "next_hop_p50_ms": lg["next_hop_p50_ms"],
        "next_hop_p99_ms": lg["next_hop_p99_ms"],
        "errors": lg["errors_by_status"],
        "decided_by": lg["decided_by"],
        "per_cell": cells,
        "slot_overruns": sum(c["slot_overruns"] for c in cells),
    }))


if __name__ == "__main__":
    main()
