#!/usr/bin/env python3
"""Figures from an `agdrp serve` /metrics scrape, as JSON (used by benches/overload).

    benches/prom_summary.py METRICS_FILE

in-cell next-hop quantiles (the upper bound of the agdrp_next_hop_duration_seconds bucket that
holds them, ms), slots and slot overruns, every agdrp_grpc_shed_total / agdrp_http_shed_total
reason, and records the store counted lost.
"""
import json
import sys


def main():
    m, buckets = {}, []
    for line in open(sys.argv[1]):
        if line.startswith("#") or not line.strip():
            continue
        k, v = line.rsplit(" ", 1)
        m[k] = float(v)
        if k.startswith("agdrp_next_hop_duration_seconds_bucket"):
            le = k.split('le="')[1].split('"')[0]
            buckets.append((float("inf") if le == "+Inf" else float(le), float(v)))
    total = m.get("agdrp_next_hop_duration_seconds_count", 0)

    def q(p):
        for le, c in sorted(buckets):
            if total and c >= p * total:
                return le * 1e3
        return None

    def by_reason(prefix):
        return {
            k.split('reason="')[1].split('"')[0]: int(v)
            for k, v in m.items()
            if k.startswith(prefix + "{") and 'reason="' in k
        }

    print(json.dumps({
        "next_hops_in_cell": int(total),
        "in_cell_p50_ms_le": q(0.5),
        "in_cell_p99_ms_le": q(0.99),
        "in_cell_p999_ms_le": q(0.999),
        "slots": int(m.get("agdrp_slot_duration_seconds_count", 0)),
        "slot_overruns": int(m.get("agdrp_slot_overruns_total", 0)),
        "grpc_shed": by_reason("agdrp_grpc_shed_total"),
        "http_shed": by_reason("agdrp_http_shed_total"),
        "store_lost": int(sum(v for k, v in m.items() if k.startswith("agdrp_store_lost_total"))),
    }))


if __name__ == "__main__":
    main()
