#!/usr/bin/env python3
"""Per-cell NATS traffic and estimate propagation from two /metrics scrapes of every cell.

    benches/cluster_summary.py WINDOW_S DIR

DIR holds cell-<i>.a.prom and cell-<i>.b.prom, scraped WINDOW_S apart (benches/cluster).
Prints JSON: per cell, estimate batches and bytes put per second, batches and bytes read per
second, slot overruns in the window; and over the city, the propagation delay (published →
received) p50/p99 from the agdrp_cluster_estimate_delay_seconds histogram (the window's
counts; linear inside the bucket that holds the quantile).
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


def total(m, prefix):
    return sum(v for k, v in m.items() if k.startswith(prefix))


def main():
    window, d = float(sys.argv[1]), sys.argv[2]
    cells, buckets = [], {}
    for a_path in sorted(glob.glob(os.path.join(d, "cell-*.a.prom")),
                         key=lambda p: int(re.findall(r"cell-(\d+)", p)[0])):
        i = int(re.findall(r"cell-(\d+)", a_path)[0])
        a, b = scrape(a_path), scrape(a_path.replace(".a.prom", ".b.prom"))

        def rate(prefix):
            return (total(b, prefix) - total(a, prefix)) / window

        cells.append({
            "cell": i,
            "put_batches_per_s": rate('agdrp_cluster_published_total{kind="estimates"}'),
            "put_bytes_per_s": rate('agdrp_cluster_published_bytes_total{kind="estimates"}'),
            "read_batches_per_s": rate("agdrp_cluster_received_total"),
            "read_bytes_per_s": rate("agdrp_cluster_received_bytes_total"),
            "publish_failed": total(b, "agdrp_cluster_publish_failed_total") - total(a, "agdrp_cluster_publish_failed_total"),
            "slot_overruns": b.get("agdrp_slot_overruns_total", 0) - a.get("agdrp_slot_overruns_total", 0),
            "slots": b.get("agdrp_slot_duration_seconds_count", 0) - a.get("agdrp_slot_duration_seconds_count", 0),
        })
        for k, v in b.items():
            if k.startswith("agdrp_cluster_estimate_delay_seconds_bucket"):
                le = k.split('le="')[1].split('"')[0]
                le = float("inf") if le == "+Inf" else float(le)
                buckets[le] = buckets.get(le, 0) + v - a.get(k, 0)
    edges = sorted(buckets)
    n = buckets.get(float("inf"), 0)

    def q(p):
        lo, below = 0.0, 0.0
        for le in edges:
            c = buckets[le]
            if n and c >= p * n:
                if le == float("inf"):
                    return None
                frac = (p * n - below) / max(c - below, 1e-9)
                return 1e3 * (lo + frac * (le - lo))
            lo, below = le, c
        return None

    print(json.dumps({
        "window_s": window,
        "cells": cells,
        "batches_read": n,
        "delay_p50_ms": q(0.5),
        "delay_p99_ms": q(0.99),
        "put_batches_per_s_city": sum(c["put_batches_per_s"] for c in cells),
        "put_bytes_per_s_city": sum(c["put_bytes_per_s"] for c in cells),
        "read_bytes_per_s_city": sum(c["read_bytes_per_s"] for c in cells),
    }, indent=1))


if __name__ == "__main__":
    main()
