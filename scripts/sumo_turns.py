#!/usr/bin/env python3
"""How often the routes of a SUMO route file turn: the mean number of turns a route makes and
its mean number of edges, so two route sets of the same lengths can be told apart by their
shape (a SUMO vehicle slows for every turn and yields on many; free-flow link times do not
see it, so a router's tie-breaks between equal paths show up in SUMO's trip times).

    sumo_turns.py NET.net.xml ROUTES.xml [ROUTES.xml ...]

A turn is a change of heading of more than 30° from the end of one edge to the start of the
next, a U-turn one of more than 150° (counted among the turns too). Reads `<vehicle>`s with a `<route>` (duarouter's output, a replay of
scripts/sumo_replay.py, a vehroute output: the last route of a distribution); prints one line
per file: vehicles, edges a route, turns a route, U-turns a route."""
import math
import sys

import sumolib

from sumo_replay import driven_routes

TURN_DEG = 30.0
UTURN_DEG = 150.0


def heading(a, b):
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def turns(net, edges):
    """(turns, U-turns) along a route: heading changes over TURN_DEG, and over UTURN_DEG."""
    n = u = 0
    for e, f in zip(edges, edges[1:]):
        s, t = net.getEdge(e).getShape(), net.getEdge(f).getShape()
        d = abs((heading(t[0], t[1]) - heading(s[-2], s[-1]) + 180.0) % 360.0 - 180.0)
        n += d > TURN_DEG
        u += d > UTURN_DEG
    return n, u


def main(net_file, files):
    net = sumolib.net.readNet(net_file)
    for f in files:
        rs = list(driven_routes(f).values())
        if not rs:
            print(f"{f}: no routes")
            continue
        edges = sum(len(r) for r in rs) / len(rs)
        tu = [turns(net, r) for r in rs]
        t, u = (sum(x[i] for x in tu) / len(rs) for i in (0, 1))
        print(f"{f}: {len(rs)} vehicles, {edges:.3f} edges a route, {t:.3f} turns a route, "
              f"{u:.3f} U-turns a route")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: sumo_turns.py NET.net.xml ROUTES.xml [ROUTES.xml ...]")
    main(sys.argv[1], sys.argv[2:])
