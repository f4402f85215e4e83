#!/usr/bin/env python3
"""Slowloris against agdrp's HTTP listener (issue #24 §3; run by benches/overload slowhttp).

    benches/slow_http.py HOST PORT N [--trickle-s S] [--wait-s W]

Opens N TCP connections to HOST:PORT, one after another, each sending the start of a request
header that it never finishes (one more header line every S seconds, default 1: a trickle must
not extend the server's header-read timeout), and notes when the server closes each (EOF or
reset). Stops when all are closed or after W seconds (default 30). Prints one JSON object:
opened / failed connects, how many were closed and after how long (quantiles in seconds from
each connection's open), and how many were still open at the end. The caller raises
`ulimit -n` (N descriptors are needed at once).
"""
import json
import selectors
import socket
import sys
import time


def quantile(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def main():
    args = sys.argv[1:]
    host, port, n = args[0], int(args[1]), int(args[2])
    trickle = float(args[args.index("--trickle-s") + 1]) if "--trickle-s" in args else 1.0
    wait = float(args[args.index("--wait-s") + 1]) if "--wait-s" in args else 30.0
    sel = selectors.DefaultSelector()
    opened, failed = {}, 0
    begun = time.monotonic()
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(3.0)
        try:
            s.connect((host, port))
            s.sendall(b"GET /metrics HTTP/1.1\r\nHost: x\r\n")
        except OSError:
            failed += 1
            s.close()
            continue
        s.setblocking(False)
        opened[s.fileno()] = (s, time.monotonic())
        sel.register(s, selectors.EVENT_READ)
    connect_s = time.monotonic() - begun
    closed = []  # seconds from open to close
    next_trickle = time.monotonic() + trickle
    deadline = begun + wait
    while opened and time.monotonic() < deadline:
        for key, _ in sel.select(timeout=0.1):
            s = key.fileobj
            try:
                data = s.recv(4096)
            except OSError:
                data = b""
            if not data:  # EOF or reset: the server closed it
                _, t0 = opened.pop(s.fileno())
                closed.append(time.monotonic() - t0)
                sel.unregister(s)
                s.close()
        if trickle > 0 and time.monotonic() >= next_trickle:
            next_trickle += trickle
            for fd, (s, t0) in list(opened.items()):
                try:
                    s.send(b"X-Slow: 1\r\n")
                except OSError:
                    opened.pop(fd)
                    closed.append(time.monotonic() - t0)
                    sel.unregister(s)
                    s.close()
    out = {
        "requested": n,
        "opened": n - failed,
        "connect_failed": failed,
        "connect_phase_s": round(connect_s, 3),
        "closed": len(closed),
        "still_open": len(opened),
        "closed_under_1s": sum(1 for c in closed if c < 1.0),
        "close_s_p50": quantile(closed, 0.5),
        "close_s_p99": quantile(closed, 0.99),
        "close_s_max": max(closed) if closed else None,
        "trickle_s": trickle,
    }
    print(json.dumps(out))
    for s, _ in opened.values():
        s.close()


if __name__ == "__main__":
    main()
