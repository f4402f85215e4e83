#!/usr/bin/env python3
"""SUMO vehicles as agdrp vehicles (issue #26 §3): a co-simulation bridge over the real gRPC API.

SUMO (through libsumo) drives the cars; agdrp's server plays the base station. For every SUMO
vehicle the bridge is that vehicle's client, with its own credential:

- on departure it calls `Attach` (origin: the junction its first edge leaves, destination: the
  junction its last edge reaches) and opens its `Grants` stream;
- on every RB granted to it it `Report`s its SUMO position (the edge as the link `FROM->TO`
  and the lane position as the offset; on a junction's internal lane, that junction) and speed,
  and only then: a vehicle the BS gives no RB stays stale to it;
- a few seconds before each junction (`--lookahead-s`, at least `--lookahead-m`) it asks
  `NextHop` there and follows the answer in SUMO (`vehicle.setRoute` to its edge and the next,
  and with `--route-ahead sumo` SUMO's fastest path on from there, which the next answer
  replaces);
  the BS answers only where it can believe the vehicle stands (it has reported on the edge, or
  the BS sent it there), so until then the bridge asks again each step, and a vehicle that
  reaches the junction unanswered keeps SUMO's own route for that hop (counted);
- at its destination it asks `NextHop` there, which ends its trip (`arrived`); a vehicle SUMO
  takes out elsewhere is detached.

Clock: SUMO's step is the BS's slot (`--step-length` = the slot's model length, which the
server's `SlotTick` gives); the bridge steps SUMO once per slot tick of the server's `Clock`
stream, so SUMO time = slot × slot length from the slot the bridge started in. Run the server
with a `--time-scale` the bridge keeps up with (1 is real time).

    python agdrp_sumo.py --target 127.0.0.1:50051 --net grid.net.xml --routes trips.xml \
        --tripinfo tripinfo.xml --end 300 [--stats stats.json]

The network must be the one the server runs (`network.file = "grid.net.xml"` in its
scenario: docs/SUMO.md). Prints one JSON line of counts at the end (and writes it to --stats).
"""
import argparse
import json
import os
import queue
import sys
import tempfile
import threading
import time

import grpc
import libsumo as traci
import sumolib

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def load_stubs(proto_root):
    """Generates the Python stubs of agdrp's proto into a temporary folder and imports them."""
    out = tempfile.mkdtemp(prefix="agdrp-stubs-")
    from grpc_tools import protoc

    rc = protoc.main(["protoc", f"-I{proto_root}", f"--python_out={out}", f"--grpc_python_out={out}",
                      os.path.join(proto_root, "agdrp/v1/bs.proto")])
    if rc != 0:
        sys.exit(f"agdrp_sumo: protoc failed on {proto_root} ({rc})")
    sys.path.insert(0, out)
    from agdrp.v1 import bs_pb2, bs_pb2_grpc  # noqa: E402

    return bs_pb2, bs_pb2_grpc


def junction_of_internal(edge_id):
    """The junction an internal edge (`:J_3`, SUMO's lane-to-lane connection inside J) crosses."""
    return edge_id[1:].rsplit("_", 1)[0]


class Vehicle:
    """One SUMO vehicle's agdrp session."""

    def __init__(self, vid, agdrp_id, token, destination, last_edge=None):
        self.vid = vid  # SUMO's id
        self.id = agdrp_id  # the BS's
        self.meta = (("authorization", f"Bearer {token}"),)
        self.destination = destination
        self.last_edge = last_edge  # its route's last edge at departure (into the destination)
        self.route_end = last_edge  # its SUMO route's last edge now: where SUMO will take it out
        self.seq = 0
        self.asked_on = None  # the edge whose end junction's next hop is answered
        self.call = None  # its Grants stream


class Bridge:
    def __init__(self, args, pb, pbg):
        self.args, self.pb = args, pb
        self.channel = grpc.insecure_channel(args.target)
        self.stub = pbg.BaseStationStub(self.channel)
        self.net = sumolib.net.readNet(args.net)
        self.vehicles = {}
        self.grants = queue.Queue()
        self.counts = dict(attached=0, attach_refused=0, reports=0, reports_refused=0,
                           reports_teleporting=0, next_hops=0,
                           followed=0, not_a_connection=0, round_trips_skipped=0, unanswered_hops=0, arrived=0, detached_elsewhere=0,
                           arrived_unconfirmed=0, arrived_elsewhere=0, end_failed=0, grants_missed=0, slots=0,
                           late_slots=0)

    # --- mapping between SUMO and agdrp names --------------------------------------------
    def edge_ends(self, edge_id):
        e = self.net.getEdge(edge_id)
        return e.getFromNode().getID(), e.getToNode().getID()

    def link(self, edge_id):
        a, b = self.edge_ends(edge_id)
        return f"{a}->{b}"

    def edge_between(self, a, b, after=None):
        """A normal edge from junction a to b that cars may use; of several (a split
        carriageway, which agdrp's import merges into one link), one SUMO connects from the
        edge `after`."""
        edges = [e for e in self.net.getNode(a).getOutgoing()
                 if e.getToNode().getID() == b and e.getFunction() == "" and e.allows("passenger")]
        if after is not None and len(edges) > 1:
            connected = self.net.getEdge(after).getOutgoing()
            edges.sort(key=lambda e: e not in connected)
        return edges[0].getID() if edges else None

    def position(self, vid):
        """Where SUMO has the vehicle, as a report; None while SUMO teleports it out of a jam
        (it is on no road then: nothing true to report)."""
        road = traci.vehicle.getRoadID(vid)
        if road == "":
            return None
        if road.startswith(":"):  # an internal lane: the vehicle is crossing that junction
            junction = junction_of_internal(road)
            return self.pb.ReportRequest(at_intersection=self.pb.AtIntersection(name=junction))
        length = self.net.getEdge(road).getLength()
        pos = min(max(traci.vehicle.getLanePosition(vid), 0.0), length)
        return self.pb.ReportRequest(on_link=self.pb.OnLink(link_id=self.link(road), offset_m=pos))

    # --- the vehicle calls ------------------------------------------------------------------
    def attach(self, vid):
        route = traci.vehicle.getRoute(vid)
        origin = self.edge_ends(route[0])[0]
        destination = self.edge_ends(route[-1])[1]
        if origin == destination:
            # A trip that ends where it began (e.g. an edge and its reverse): no BS trip.
            self.counts["round_trips_skipped"] += 1
            return
        try:
            r = self.stub.Attach(self.pb.AttachRequest(vehicle_id=self.args.id_prefix + vid,
                                                       origin=origin, destination=destination))
        except grpc.RpcError as e:
            self.counts["attach_refused"] += 1
            print(f"agdrp_sumo: Attach {vid}: {e.code().name}: {e.details()}", file=sys.stderr)
            return
        v = Vehicle(vid, self.args.id_prefix + vid, r.session_token, destination, route[-1])
        self.vehicles[vid] = v
        self.counts["attached"] += 1
        v.call = self.stub.Grants(self.pb.GrantsRequest(vehicle_id=v.id), metadata=v.meta)
        threading.Thread(target=self.read_grants, args=(v,), daemon=True).start()

    def read_grants(self, v):
        try:
            for g in v.call:
                if g.HasField("redirect"):
                    return
                self.grants.put((v.vid, g.slot, g.rb))
        except grpc.RpcError:
            return  # cancelled at detach, or the server went away

    def report(self, v, slot, rb):
        req = self.position(v.vid)
        if req is None:
            self.counts["reports_teleporting"] += 1
            return False
        req.vehicle_id = v.id
        v.seq += 1
        req.speed_mps = max(traci.vehicle.getSpeed(v.vid), 0.0)
        req.vehicle_time_ms = int(time.time() * 1000)
        req.slot, req.rb, req.seq = slot, rb, v.seq
        try:
            r = self.stub.Report(req, metadata=v.meta)
            self.counts["reports"] += 1
            return r.arrived
        except grpc.RpcError:
            self.counts["reports_refused"] += 1
            return False

    def route(self, v):
        road = traci.vehicle.getRoadID(v.vid)
        if road.startswith(":") or road == "" or v.asked_on == road:
            return
        _, end = self.edge_ends(road)
        if end == v.destination:
            v.asked_on = road
            return
        length = self.net.getEdge(road).getLength()
        left = length - traci.vehicle.getLanePosition(v.vid)
        speed = traci.vehicle.getSpeed(v.vid)
        if left > max(self.args.lookahead_m, speed * self.args.lookahead_s):
            return
        try:
            r = self.stub.NextHop(self.pb.NextHopRequest(vehicle_id=v.id, at=end), metadata=v.meta)
        except grpc.RpcError as e:
            if e.code() != grpc.StatusCode.FAILED_PRECONDITION:
                print(f"agdrp_sumo: NextHop {v.vid}: {e.code().name}: {e.details()}", file=sys.stderr)
            if left < max(speed * self.args.step_s * 2, 1.0):
                v.asked_on = road  # too late: SUMO's own route takes this hop
                self.counts["unanswered_hops"] += 1
            return
        self.counts["next_hops"] += 1
        v.asked_on = road
        nxt = self.edge_between(end, r.next_intersection, after=road)
        if nxt is None:
            print(f"agdrp_sumo: {v.vid}: no edge {end} -> {r.next_intersection}", file=sys.stderr)
            return
        new_route = [road, nxt] + self.ahead(v, nxt)
        try:
            traci.vehicle.setRoute(v.vid, new_route)
        except traci.TraCIException:
            # A turn SUMO cannot drive: the import bans every turn without a connection, so only
            # a network imported without them (or an edited one) gets here; SUMO's own route
            # takes this hop.
            self.counts["not_a_connection"] += 1
            return
        self.counts["followed"] += 1
        v.route_end = new_route[-1]

    def ahead(self, v, nxt):
        """The route past the BS's next hop, which the BS's next answer replaces.

        `--route-ahead hop`: nothing, unless `nxt` is shorter than `--lookahead-m` — then SUMO's
        path on until an edge at least that long (or the destination). A vehicle crosses an edge
        of a few metres (OpenStreetMap networks have many) within a step or two, before the
        bridge can ask the next hop at its end, and SUMO takes a vehicle out where its route ends.
        `sumo`: SUMO's fastest path from `nxt` to the destination junction, so the vehicle always
        knows a way on — SUMO vehicles choose lanes and approach junctions by the route ahead."""
        if v.last_edge is None or self.edge_ends(nxt)[1] == v.destination:
            return []
        if self.args.route_ahead == "hop" and self.net.getEdge(nxt).getLength() >= self.args.lookahead_m:
            return []
        try:
            rest = traci.simulation.findRoute(nxt, v.last_edge).edges
        except traci.TraCIException:
            return []
        if not rest or rest[0] != nxt:
            return []
        # Up to the first edge into the destination: a path to the junction, not through it
        # (SUMO's path to that one last edge may cross the destination first, and the BS
        # ends the trip there).
        ahead = []
        for e in rest[1:]:
            ahead.append(e)
            if self.edge_ends(e)[1] == v.destination:
                break
            if self.args.route_ahead == "hop" and self.net.getEdge(e).getLength() >= self.args.lookahead_m:
                break
        return ahead

    def finish(self, vid, at_destination):
        v = self.vehicles.pop(vid, None)
        if v is None:
            return
        try:
            if (at_destination and v.route_end is not None
                    and self.edge_ends(v.route_end)[1] != v.destination):
                # SUMO took it out where its route ended, short of its destination (a hop the
                # bridge could not ask in time): not an arrival.
                self.stub.Detach(self.pb.DetachRequest(vehicle_id=v.id), metadata=v.meta)
                self.counts["arrived_elsewhere"] += 1
                return
            if at_destination:
                try:
                    r = self.stub.NextHop(self.pb.NextHopRequest(vehicle_id=v.id, at=v.destination),
                                          metadata=v.meta)
                    if r.arrived:
                        self.counts["arrived"] += 1
                        return
                except grpc.RpcError as e:
                    if e.code() != grpc.StatusCode.FAILED_PRECONDITION:
                        raise
                # The BS cannot believe it is there (no report on its last link): detached.
                self.stub.Detach(self.pb.DetachRequest(vehicle_id=v.id), metadata=v.meta)
                self.counts["arrived_unconfirmed"] += 1
                return
            self.stub.Detach(self.pb.DetachRequest(vehicle_id=v.id), metadata=v.meta)
            self.counts["detached_elsewhere"] += 1
        except grpc.RpcError as e:
            self.counts["end_failed"] += 1
            print(f"agdrp_sumo: ending {vid}: {e.code().name}: {e.details()}", file=sys.stderr)
        finally:
            v.call.cancel()

    # --- the loop ---------------------------------------------------------------------------
    def read_clock(self, ticks):
        """Keeps only the newest slot of the server's clock (a slow bridge catches up)."""
        try:
            for tick in ticks:
                with self.tick:
                    self.server_slot = tick.slot
                    self.tick.notify()
        except grpc.RpcError:
            pass
        with self.tick:
            self.clock_ended = True
            self.tick.notify()

    def step(self):
        """One SUMO step (one slot): arrivals, departures, the reports on fresh grants, next hops."""
        traci.simulationStep()
        self.sumo_slot += 1
        self.counts["slots"] += 1
        for vid in traci.simulation.getArrivedIDList():
            self.finish(vid, at_destination=True)
        for vid in traci.simulation.getDepartedIDList():
            self.attach(vid)
        while True:
            try:
                vid, slot, rb = self.grants.get_nowait()
            except queue.Empty:
                break
            v = self.vehicles.get(vid)
            if v is None:
                continue
            if slot + self.args.grant_grace_slots < self.server_slot:
                self.counts["grants_missed"] += 1  # too old to use: the bridge fell behind
                continue
            self.report(v, slot, rb)
        for v in list(self.vehicles.values()):
            self.route(v)

    def run(self):
        ticks = self.stub.Clock(self.pb.ClockRequest())
        first = next(ticks)
        self.args.step_s = first.slot_ms / 1000.0
        cmd = [os.path.join(os.environ["SUMO_HOME"], "bin", "sumo"), "-n", self.args.net,
               "-r", self.args.routes, "--step-length", str(self.args.step_s),
               "--tripinfo-output", self.args.tripinfo, "--no-step-log", "true",
               "--end", str(self.args.end), "--seed", str(self.args.seed),
               # Trips may name junctions (randomTrips --junction-taz), as agdrp's do.
               "--junction-taz"]
        if self.args.vehroute:
            # Every vehicle's driven edges (SUMO keeps the passed edges in a replaced route), so a
            # run's routes can be replayed in SUMO alone (scripts/sumo_replay.py).
            cmd += ["--vehroute-output", self.args.vehroute, "--vehroute-output.last-route", "true",
                    "--vehroute-output.write-unfinished", "true"]
        traci.start(cmd)
        self.tick = threading.Condition()
        self.server_slot, self.sumo_slot, self.clock_ended = first.slot, first.slot, False
        threading.Thread(target=self.read_clock, args=(ticks,), daemon=True).start()
        done = False
        while not done:
            with self.tick:
                while self.server_slot <= self.sumo_slot and not self.clock_ended:
                    self.tick.wait()
                target, ended = self.server_slot, self.clock_ended
            if ended:
                print("agdrp_sumo: the server's clock ended", file=sys.stderr)
                break
            if target > self.sumo_slot + 1:
                self.counts["late_slots"] += target - self.sumo_slot - 1
            while self.sumo_slot < target:
                self.step()
                if traci.simulation.getMinExpectedNumber() == 0 or traci.simulation.getTime() >= self.args.end:
                    done = True
                    break
        self.counts["server_slots"] = self.server_slot - first.slot
        for vid in list(self.vehicles):
            self.finish(vid, at_destination=False)
        traci.close()
        ticks.cancel()
        return self.counts


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--target", required=True, help="the server's gRPC address, host:port")
    p.add_argument("--net", required=True, help="the SUMO network the server runs")
    p.add_argument("--routes", required=True, help="SUMO trips or routes (randomTrips.py)")
    p.add_argument("--tripinfo", required=True, help="where SUMO writes its tripinfo output")
    p.add_argument("--end", type=float, default=3600, help="SUMO end time (s)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--lookahead-s", type=float, default=3.0)
    p.add_argument("--lookahead-m", type=float, default=20.0)
    p.add_argument("--stats", help="also write the counts here (JSON)")
    p.add_argument("--vehroute", help="also write SUMO's vehroute output (each vehicle's driven "
                                      "route) here")
    p.add_argument("--route-ahead", choices=("hop", "sumo"), default="hop",
                   help="what a vehicle's SUMO route holds past the BS's next hop: nothing, "
                        "or SUMO's path on to an edge of at least --lookahead-m if the hop's "
                        "edge is shorter (hop); SUMO's fastest path to its destination (sumo)")
    p.add_argument("--grant-grace-slots", type=int, default=1,
                   help="the server's --grant-grace-slots: older grants are not reported on")
    p.add_argument("--id-prefix", default="sumo-", help="the BS's vehicle id is this + SUMO's")
    p.add_argument("--proto", default=os.path.join(ROOT, "proto"))
    args = p.parse_args()
    if "SUMO_HOME" not in os.environ:
        sys.exit("agdrp_sumo: SUMO_HOME is not set (scripts/sumo-env --print-sumo-home)")
    pb, pbg = load_stubs(args.proto)
    counts = Bridge(args, pb, pbg).run()
    line = json.dumps(counts, sort_keys=True)
    print(line)
    if args.stats:
        with open(args.stats, "w") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main()
