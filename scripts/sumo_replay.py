#!/usr/bin/env python3
"""A co-simulation's routes as a SUMO route file, so SUMO can drive them again without the
bridge (issue #26 §3: the bridge's own cost apart from the routing).

Under the bridge a SUMO vehicle learns each turn a few seconds before the junction (its route
ends one edge ahead until the BS answers); replayed, the same vehicle holds the same edges from
its departure, as under `duarouter`. The difference of the two runs' tripinfo, vehicle by
vehicle, is what the bridge costs on those routes; the replay against `duarouter` is what the
routes cost or gain.

    sumo_replay.py VEHROUTE.xml TRIPS.xml OUT.rou.xml

VEHROUTE.xml: SUMO's vehroute output of the bridge's run (`agdrp_sumo.py --vehroute`, with
`--vehroute-output.last-route`: one `<route>` per vehicle, the passed edges kept by SUMO when a
route is replaced). TRIPS.xml: the run's trips; each replayed vehicle keeps its trip's id,
departure time and other attributes (its origin and destination junctions become the route).
A trip with no driven route (SUMO never inserted it) is left out; trips that ended short of
their destination under the bridge replay the edges they drove. Prints the counts to stderr."""
import sys
import xml.etree.ElementTree as ET

# A trip's attributes that name where it goes: the replayed route replaces them.
WHERE = ("from", "to", "via", "fromJunction", "toJunction", "fromTaz", "toTaz")


def driven_routes(vehroute):
    """SUMO vehicle id → its route's edges, from a vehroute output (the edges it drove) or any
    route file of `<vehicle>`s with routes (duarouter's, a replay)."""
    routes = {}
    for v in ET.parse(vehroute).getroot().iter("vehicle"):
        r = v.find("route")
        if r is None:  # without last-route: the last of the route distribution
            dist = v.find("routeDistribution")
            r = dist.findall("route")[-1] if dist is not None else None
        if r is not None and r.get("edges"):
            routes[v.get("id")] = r.get("edges").split()
    return routes


def replay(vehroute, trips_in, out):
    """Writes OUT: TRIPS_IN's trips as vehicles on their driven routes; returns (kept, left out)."""
    routes = driven_routes(vehroute)
    tree = ET.parse(trips_in)
    root = tree.getroot()
    kept = left_out = 0
    children = []
    for t in root:
        if t.tag != "trip":
            children.append(t)
            continue
        edges = routes.get(t.get("id"))
        if edges is None:
            left_out += 1
            continue
        v = ET.Element("vehicle", {k: x for k, x in t.attrib.items() if k not in WHERE})
        ET.SubElement(v, "route", edges=" ".join(edges))
        children.append(v)
        kept += 1
    root[:] = children
    tree.write(out, encoding="UTF-8", xml_declaration=True)
    return kept, left_out


def main(vehroute, trips_in, out):
    kept, left_out = replay(vehroute, trips_in, out)
    print(f"sumo_replay: {kept} vehicles on their driven routes, {left_out} trips without one",
          file=sys.stderr)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit("usage: sumo_replay.py VEHROUTE.xml TRIPS.xml OUT.rou.xml")
    main(*sys.argv[1:])
