#!/usr/bin/env python3
"""Keeps the <trip>s of a SUMO route file whose fromJunction and toJunction are intersections
of an agdrp network (the JSON `agdrp network import` writes), so the same demand can drive
SUMO and agdrp: the import leaves out junctions outside the network's largest strongly
connected part, and those no car edge touches (docs/SUMO.md).

    sumo_keep_held.py TRIPS_IN.xml NETWORK.json TRIPS_OUT.xml

Prints how many trips it kept and dropped to stderr."""
import json
import sys
import xml.etree.ElementTree as ET


def main(trips_in, network, trips_out):
    with open(network) as f:
        held = {i["id"] for i in json.load(f)["intersections"]}
    tree = ET.parse(trips_in)
    root = tree.getroot()
    dropped = 0
    for t in list(root.findall("trip")):
        if t.get("fromJunction") not in held or t.get("toJunction") not in held:
            root.remove(t)
            dropped += 1
    tree.write(trips_out, encoding="UTF-8", xml_declaration=True)
    kept = len(root.findall("trip"))
    print(f"sumo_keep_held: kept {kept} trips, dropped {dropped} (a junction agdrp's import left out)",
          file=sys.stderr)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
