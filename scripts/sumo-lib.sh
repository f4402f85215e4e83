# Shared by scripts/sumo-compare and scripts/sumo-vs-model (sourced, not run): the network and
# the trips both drive. Expects ROOT, AGDRP, PY, SUMO_HOME; GRID, LENGTH, LANES, END; NET and
# SUMMARY_ONLY as the scripts document them; runs in the output directory.

# NETFILE: NET copied here, or a GRID × GRID netgenerate grid (LENGTH m blocks, LANES lanes,
# turnarounds everywhere: the model allows U-turns); net.json its agdrp import, import.log the
# import's notes. Under SUMMARY_ONLY only NETFILE is set.
sumo_network() {
  if [[ -n "${NET:-}" ]]; then
    NETFILE="net.net.xml"; [[ "$NET" == *.gz ]] && NETFILE="net.net.xml.gz"
  else
    NETFILE="grid.net.xml"
  fi
  [[ -n "${SUMMARY_ONLY:-}" ]] && return
  if [[ -n "${NET:-}" ]]; then
    cp "$NET" "$NETFILE"
  else
    "$SUMO_HOME/bin/netgenerate" --grid --grid.number "$GRID" --grid.length "$LENGTH" \
      --default.lanenumber "$LANES" --no-turnarounds.geometry false -o "$NETFILE" >/dev/null
  fi
  "$AGDRP" network import "$NETFILE" --out net.json 2>import.log
}

# sumo_trips DIR PERIOD SEED: DIR/trips.xml, randomTrips' trips between junctions (agdrp's
# CVs go junction to junction; over car edges on a NET), a departure every PERIOD s for END s,
# kept where agdrp's import holds both junctions (all of them on a grid; DIR/trips-all.xml has
# every one).
sumo_trips() {
  "$PY" "$SUMO_HOME/tools/randomTrips.py" -n "$NETFILE" -e "$END" -p "$2" --seed "$3" \
    --junction-taz ${NET:+--vclass passenger} -o "$1/trips-all.xml" >/dev/null
  "$PY" "$ROOT/scripts/sumo_keep_held.py" "$1/trips-all.xml" net.json "$1/trips.xml" 2>/dev/null
}

# sumo_duarouter DIR: DIR/routes.rou.xml, static shortest paths for DIR/trips.xml.
sumo_duarouter() {
  "$SUMO_HOME/bin/duarouter" -n "$NETFILE" --route-files "$1/trips.xml" -o "$1/routes.rou.xml" \
    --junction-taz --ignore-errors --no-step-log >/dev/null 2>&1
}

# SUMO's rerouting device as sumo-compare runs it: every vehicle reroutes every 10 s on fresh
# edge travel times.
REROUTING=(--device.rerouting.probability 1 --device.rerouting.period 10)

# sumo_alone ROUTES TRIPINFO SEED [OPTION...]: SUMO alone (no bridge) on ROUTES (trips between
# junctions or vehicles with routes), 100 ms steps, SUMO seed SEED, its tripinfo to TRIPINFO.
# Every static run of sumo-compare is one: duarouter's, the rerouting device's, each replay.
sumo_alone() {
  local routes="$1" tripinfo="$2" seed="$3"; shift 3
  "$SUMO_HOME/bin/sumo" -n "$NETFILE" -r "$routes" --step-length 0.1 --junction-taz "$@" \
    --tripinfo-output "$tripinfo" --no-step-log --seed "$seed" >/dev/null 2>&1
}

# sumo_replay DIR LABEL SEED: SUMO alone on the routes the bridge's run LABEL drove
# (DIR/vehroute-agdrp-LABEL.xml, scripts/sumo_replay.py), each vehicle holding its whole route
# from departure; writes DIR/tripinfo-replay-agdrp-LABEL.xml. Set apart from that run's
# tripinfo it is the bridge's own cost on those routes.
sumo_replay() {
  "$PY" "$ROOT/scripts/sumo_replay.py" "$1/vehroute-agdrp-$2.xml" "$1/trips.xml" \
    "$1/replay-agdrp-$2.rou.xml" 2>/dev/null
  sumo_alone "$1/replay-agdrp-$2.rou.xml" "$1/tripinfo-replay-agdrp-$2.xml" "$3"
}

# sumo_spread DIR METHOD ROUTES "SEED..." [OPTION...]: SUMO alone on the fixed routes ROUTES
# once per SUMO seed, DIR/spread/tripinfo-METHOD-sSEED.xml each (kept: a seed run once is not
# run again): how far SUMO's own randomness (departure speeds, driver imperfection, who wins a
# junction) moves a mean trip time when no route changes. OPTIONs go to SUMO (the rerouting
# device's, for its runs on the trips).
sumo_spread() {
  local dir="$1" method="$2" routes="$3" seeds="$4"; shift 4
  mkdir -p "$dir/spread"
  for s in $seeds; do
    [[ -f "$dir/spread/tripinfo-$method-s$s.xml" ]] ||
      sumo_alone "$routes" "$dir/spread/tripinfo-$method-s$s.xml" "$s" "$@"
  done
}
