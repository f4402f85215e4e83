"""The bridge's own tests (no server needed): names between SUMO and agdrp, and the stubs.

    SUMO_HOME=$(scripts/sumo-env --print-sumo-home) $(scripts/sumo-env --print-python) \
        -m unittest discover -s clients/sumo
"""
import os
import subprocess
import sys
import tempfile
import types
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import agdrp_sumo  # noqa: E402


class Names(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp()
        cls.net = os.path.join(cls.dir, "grid.net.xml")
        subprocess.run([os.path.join(os.environ["SUMO_HOME"], "bin", "netgenerate"), "--grid",
                        "--grid.number", "3", "--grid.length", "200", "-o", cls.net],
                       check=True, capture_output=True)
        pb, pbg = agdrp_sumo.load_stubs(os.path.join(agdrp_sumo.ROOT, "proto"))
        args = types.SimpleNamespace(target="127.0.0.1:9", net=cls.net, lookahead_m=20.0)
        cls.bridge = agdrp_sumo.Bridge(args, pb, pbg)  # the channel connects lazily: none here

    def test_an_internal_edge_names_the_junction_it_crosses(self):
        self.assertEqual(agdrp_sumo.junction_of_internal(":B1_3"), "B1")
        self.assertEqual(agdrp_sumo.junction_of_internal(":cluster_1_2_0"), "cluster_1_2")

    def test_an_edge_is_the_link_between_its_junctions_and_back(self):
        self.assertEqual(self.bridge.edge_ends("A0A1"), ("A0", "A1"))
        self.assertEqual(self.bridge.link("A0A1"), "A0->A1")
        self.assertEqual(self.bridge.edge_between("A0", "A1"), "A0A1")
        self.assertEqual(self.bridge.edge_between("A1", "A0"), "A1A0")
        self.assertIsNone(self.bridge.edge_between("A0", "C2"))

    def test_under_route_ahead_hop_nothing_follows_the_next_hop(self):
        v = agdrp_sumo.Vehicle("0", "sumo-0", "t", "C2", last_edge="B2C2")
        self.bridge.args.route_ahead = "hop"
        self.assertEqual(self.bridge.ahead(v, "A0A1"), [])
        self.bridge.args.route_ahead = "sumo"
        self.assertEqual(self.bridge.ahead(v, "B2C2"), [], "the next hop reaches the destination")

    def test_a_vehicle_sumo_teleports_out_of_a_jam_has_no_position_to_report(self):
        real = agdrp_sumo.traci
        try:
            agdrp_sumo.traci = types.SimpleNamespace(vehicle=types.SimpleNamespace(
                getRoadID=lambda vid: "", getLanePosition=lambda vid: 0.0))
            self.assertIsNone(self.bridge.position("7"))
            agdrp_sumo.traci.vehicle.getRoadID = lambda vid: "A0A1"
            self.assertEqual(self.bridge.position("7").on_link.link_id, "A0->A1")
        finally:
            agdrp_sumo.traci = real

    def test_the_stubs_carry_the_calls_the_bridge_makes(self):
        pb = self.bridge.pb
        r = pb.ReportRequest(on_link=pb.OnLink(link_id="A0->A1", offset_m=12.5))
        self.assertEqual(r.WhichOneof("position"), "on_link")
        for call in ("Attach", "Grants", "Report", "NextHop", "Detach", "Clock"):
            self.assertTrue(hasattr(self.bridge.stub, call), call)


if __name__ == "__main__":
    unittest.main()
