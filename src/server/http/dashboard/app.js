// agdrp live dashboard: plain JavaScript, no framework, no request outside this server.
// Draws the road map from /api/v1/network and /api/v1/roads, then follows /api/v1/events
// (server-sent events, one frame about every 250 ms) to colour the links, place the vehicles
// and extend the charts.
"use strict";

(function () {
  const SVG_NS = "http://www.w3.org/2000/svg";
  const HISTORY = 240; // chart points (about a minute at 4 frames/s)
  const SVG_DOTS_MAX = 400; // beyond this many dots, draw on the canvas

  const $ = (id) => document.getElementById(id);
  const state = {
    net: null,
    roads: null,
    frame: null,
    frames: 0,
    colour: "congestion",
    aoiScale: 10,
    history: { aoi: [], bound: [], est: [], real: [], link: [] },
    proj: null,
    roadEls: [],
    dotEls: [],
  };

  const fmt = (x, d) => (x === null || x === undefined || !isFinite(x) ? "–" : Number(x).toFixed(d));

  function lerp(a, b, t) {
    return a + (b - a) * t;
  }

  // Three-stop colour ramp; stops are [r, g, b].
  function ramp(stops, t) {
    t = Math.max(0, Math.min(1, t));
    const i = t < 0.5 ? 0 : 1;
    const u = t < 0.5 ? t * 2 : (t - 0.5) * 2;
    const a = stops[i];
    const b = stops[i + 1];
    return "rgb(" + [0, 1, 2].map((k) => Math.round(lerp(a[k], b[k], u))).join(",") + ")";
  }
  const CONGESTION = [[46, 125, 50], [249, 168, 37], [198, 40, 40]];
  const AOI = [[176, 190, 197], [126, 87, 194], [74, 20, 140]];

  async function getJSON(path) {
    const r = await fetch(path, { headers: { Accept: "application/json" } });
    if (!r.ok) {
      throw new Error(path + ": HTTP " + r.status);
    }
    return r.json();
  }

  // ---- the map ---------------------------------------------------------------------------

  function projection(net) {
    const [x0, y0, x1, y1] = net.bounds;
    const ext = Math.max(x1 - x0, y1 - y0, 1);
    const m = ext * 0.08;
    return {
      w: x1 - x0 + 2 * m,
      h: y1 - y0 + 2 * m,
      ext: ext,
      x: (x) => x - x0 + m,
      y: (y) => y1 - y + m,
    };
  }

  function el(name, attrs, parent) {
    const e = document.createElementNS(SVG_NS, name);
    for (const k in attrs) {
      e.setAttribute(k, attrs[k]);
    }
    if (parent) {
      parent.appendChild(e);
    }
    return e;
  }

  function drawMap() {
    const net = state.net;
    const p = projection(net);
    state.proj = p;
    const svg = $("map");
    svg.setAttribute("viewBox", "0 0 " + p.w + " " + p.h);
    svg.setAttribute("preserveAspectRatio", "xMidYMid meet");
    const roads = $("roads");
    const nodes = $("nodes");
    const bs = $("bs");
    roads.replaceChildren();
    nodes.replaceChildren();
    bs.replaceChildren();
    // Sized by the short links (the 10th percentile, not the shortest: real cities have
    // links of a few metres), so a 20×20 city is drawn as finely as a 4×4 grid.
    const lengths = [];
    for (const l of net.links) {
      const a = net.intersections[l.from], b = net.intersections[l.to];
      const d = Math.hypot(p.x(b.x_m) - p.x(a.x_m), p.y(b.y_m) - p.y(a.y_m));
      if (d > 0) lengths.push(d);
    }
    lengths.sort((a, b) => a - b);
    const shortest = lengths.length ? lengths[Math.floor(lengths.length * 0.1)] : p.ext;
    state.unit = shortest;
    const width = Math.max(Math.min(p.ext * 0.012, shortest * 0.05), p.ext * 0.0015);
    const side = width * 0.65;
    const r = width * 1.4;
    // A road with one link is one-way: drawn on its centre line with an arrowhead.
    const perRoad = {};
    net.links.forEach((l) => { perRoad[l.road] = (perRoad[l.road] || 0) + 1; });
    let defs = svg.querySelector("defs");
    if (!defs) {
      defs = el("defs", {}, null);
      svg.insertBefore(defs, svg.firstChild);
      const m = el("marker", {
        id: "oneway", viewBox: "0 0 10 10", refX: 9, refY: 5,
        markerWidth: 3, markerHeight: 3, orient: "auto-start-reverse",
      }, defs);
      el("path", { d: "M 0 0 L 10 5 L 0 10 z", class: "oneway-arrow" }, m);
    }
    state.roadEls = net.links.map((l) => {
      const a = net.intersections[l.from];
      const b = net.intersections[l.to];
      const ax = p.x(a.x_m), ay = p.y(a.y_m), bx = p.x(b.x_m), by = p.y(b.y_m);
      const len = Math.hypot(bx - ax, by - ay) || 1;
      const dx = (bx - ax) / len, dy = (by - ay) / len;
      const oneway = perRoad[l.road] === 1;
      // Each direction of a two-way road is drawn on its own side (right-hand traffic).
      const nx = oneway ? 0 : -dy * side, ny = oneway ? 0 : dx * side;
      const trim = Math.min(r * 1.2, len / 4);
      const attrs = {
        x1: ax + dx * trim + nx, y1: ay + dy * trim + ny,
        x2: bx - dx * trim + nx, y2: by - dy * trim + ny,
        class: oneway ? "road oneway" : "road", "stroke-width": width, stroke: "#9aa5b1",
        "data-link": l.id,
      };
      if (oneway) attrs["marker-end"] = "url(#oneway)";
      const line = el("line", attrs, roads);
      line.addEventListener("mousemove", (ev) => showTip(ev, l.id));
      line.addEventListener("mouseleave", hideTip);
      return line;
    });
    const labels = net.intersections.length <= 60;
    net.intersections.forEach((i) => {
      el("circle", { cx: p.x(i.x_m), cy: p.y(i.y_m), r: r, class: "node" }, nodes);
      if (labels) {
        const t = el("text", { x: p.x(i.x_m) + r * 1.3, y: p.y(i.y_m) - r * 1.3, class: "node-label" }, nodes);
        t.setAttribute("font-size", Math.max(p.ext * 0.02, 8));
        t.textContent = i.name;
      }
    });
    const bx = p.x(net.base_station.x_m), by = p.y(net.base_station.y_m);
    el("circle", { cx: bx, cy: by, r: p.ext * 0.07, class: "bs-ring", "stroke-width": width * 0.5 }, bs);
    const s = r * 2.2;
    el("polygon", {
      points: [bx, by - s, bx - s * 0.8, by + s * 0.6, bx + s * 0.8, by + s * 0.6].join(" "),
      class: "bs-mark", "stroke-width": width * 0.3, id: "bs-marker",
    }, bs);
    const t = el("text", { x: bx + s, y: by - s * 0.6, class: "bs-label" }, bs);
    t.setAttribute("font-size", Math.max(p.ext * 0.03, 9));
    t.textContent = "BS";
    $("scenario").textContent = net.scenario;
    resizeCanvas();
  }

  // One cell of a city: the other cells' sites, the borders (intersections where roads of
  // two cells meet) and a table of the cells, refreshed every 2 s from /api/v1/cells.
  async function city() {
    let c;
    try {
      c = await getJSON("/api/v1/cells");
    } catch (e) {
      return;
    }
    if (!c || c.cells.length < 2) return;
    const p = state.proj, net = state.net, bs = $("bs");
    if (!state.cityDrawn) {
      state.cityDrawn = true;
      const owners = net.intersections.map(() => new Set());
      net.links.forEach((l) => {
        owners[l.from].add(c.link_cells[l.id]);
        owners[l.to].add(c.link_cells[l.id]);
      });
      const r = (state.unit || p.ext * 0.05) * 0.3;
      net.intersections.forEach((i, k) => {
        if (owners[k].size > 1) {
          el("circle", { cx: p.x(i.x_m), cy: p.y(i.y_m), r: r, class: "cell-border" }, bs);
        }
      });
      c.cells.forEach((cell) => {
        if (cell.this) return;
        const t = el("text", { x: p.x(cell.x_m), y: p.y(cell.y_m), class: "bs-label cell-site" }, bs);
        t.setAttribute("font-size", Math.max(p.ext * 0.025, 8));
        t.textContent = "BS " + cell.id;
      });
      $("city").hidden = false;
    }
    const body = document.querySelector("#city-cells tbody");
    body.replaceChildren();
    // Handovers per second: each cell's count (its heartbeat's) against the last poll's.
    const now = performance.now(), last = state.cityLast;
    state.cityLast = { at: now, counts: c.cells.map((cell) => cell.handovers) };
    c.cells.forEach((cell, k) => {
      const tr = document.createElement("tr");
      const lag = cell.estimate_lag_s == null ? "–" : (cell.estimate_lag_s * 1000).toFixed(1) + " ms";
      let rate = "–";
      if (last && cell.handovers != null && last.counts[k] != null) {
        rate = ((cell.handovers - last.counts[k]) / ((now - last.at) / 1000)).toFixed(1);
      }
      [cell.id + (cell.this ? " (this)" : ""), cell.alive ? "yes" : "no",
        cell.vehicles == null ? "–" : cell.vehicles, rate, cell.roads, lag].forEach((v) => {
        const td = document.createElement("td");
        td.textContent = v;
        tr.appendChild(td);
      });
      body.appendChild(tr);
    });
    setTimeout(city, 2000);
  }

  // Roads the BS believes slowed (the frames' slowed_roads): drawn dashed black on the map and
  // listed with since when, from /api/v1/incidents, fetched when the set changes.
  function markSlowed(f) {
    const slowed = new Set(f.slowed_roads || []);
    state.roadEls.forEach((e, i) => {
      const on = slowed.has(Math.floor(i / 2));
      e.classList.toggle("slowed", on);
      const w = Number(e.getAttribute("stroke-width")) || 1;
      if (on) {
        e.setAttribute("stroke-dasharray", w * 2 + " " + w * 1.2);
      } else {
        e.removeAttribute("stroke-dasharray");
      }
    });
    const key = [...slowed].join(",");
    if (key !== state.slowedKey) {
      state.slowedKey = key;
      incidents();
    }
  }

  async function incidents() {
    let v;
    try {
      v = await getJSON("/api/v1/incidents");
    } catch (e) {
      return;
    }
    const body = document.querySelector("#incidents tbody");
    body.replaceChildren();
    const row = (cells, cls) => {
      const tr = document.createElement("tr");
      if (cls) tr.className = cls;
      cells.forEach((c) => {
        const td = document.createElement("td");
        td.textContent = c;
        tr.appendChild(td);
      });
      body.appendChild(tr);
    };
    const clock = (ms) => new Date(ms).toLocaleTimeString();
    v.slowed.forEach((s) => row([s.name, clock(s.since_ms), "now", fmt(s.factor, 1) + "×"], "open"));
    v.recent.slice(0, 8).forEach((c) => row([c.name, clock(c.since_ms), fmt(c.lasted_s, 0) + " s", "cleared"]));
    $("incidents-note").textContent = v.slowed.length + " road(s) slowed now (T̂ ≥ " + v.slow_factor +
      "× free flow; clear after " + v.clear_after_s + " s under " + v.clear_factor + "×)";
  }

  function showTip(ev, id) {
    const tip = $("tip");
    const l = state.net.links[id];
    const f = state.frame;
    const road = state.roads && state.roads[id];
    const lines = [l.name + "  (road " + l.road + ")"];
    if (f) {
      const flow = f.links.flow[id];
      const cong = f.links.congestion[id];
      const chat = cong > 0 ? flow / cong : road ? road.estimated_capacity : null;
      lines.push("F̂ " + fmt(flow, 0) + "   Ĉ " + fmt(chat, 2) + "   F̂/C " + fmt(cong, 2));
      lines.push("T̂ " + fmt(f.links.travel_time_s[id], 1) + " s   AoI " + fmt(f.links.aoi_sum_slots[id], 0) + " slots");
    } else if (road) {
      lines.push("F̂ " + fmt(road.estimated_flow, 0) + "   T̂ " + fmt(road.estimated_travel_time_s, 1) + " s");
    }
    lines.push("free flow " + fmt(l.free_flow_s, 1) + " s   C " + fmt(l.capacity, 1));
    const banned = (state.banned && state.banned[id]) || [];
    if (banned.length) {
      lines.push("no turn onto " + banned.map((t) => state.net.links[t].name).join(", "));
    }
    tip.textContent = lines.join("\n");
    const box = $("map-wrap").getBoundingClientRect();
    tip.style.left = ev.clientX - box.left + 12 + "px";
    tip.style.top = ev.clientY - box.top + 12 + "px";
    tip.hidden = false;
  }

  function hideTip() {
    $("tip").hidden = true;
  }

  function colourLinks() {
    const f = state.frame;
    if (!f) {
      return;
    }
    if (state.colour === "congestion") {
      f.links.congestion.forEach((c, i) => {
        const e = state.roadEls[i];
        if (e) {
          e.setAttribute("stroke", ramp(CONGESTION, c));
        }
      });
      $("legend-lo").textContent = "0";
      $("legend-hi").textContent = "≥ 1";
    } else {
      // Scale to the largest link AoI seen lately (decaying), so the ramp stays readable.
      const max = Math.max(0, ...f.links.aoi_sum_slots);
      state.aoiScale = Math.max(10, max, state.aoiScale * 0.98);
      f.links.aoi_sum_slots.forEach((a, i) => {
        const e = state.roadEls[i];
        if (e) {
          e.setAttribute("stroke", f.links.flow[i] > 0 ? ramp(AOI, a / state.aoiScale) : "#cfd8dc");
        }
      });
      $("legend-lo").textContent = "0";
      $("legend-hi").textContent = fmt(state.aoiScale, 0) + " slots";
    }
    $("legend-bar").className = "bar " + state.colour;
  }

  // A dot's opacity: 1 when fresh, fading to 0.15 as its AoI reaches a few times the bound.
  function alpha(aoi, bound) {
    const span = Math.max(10, 4 * (bound + 1));
    return Math.max(0.15, 1 - aoi / span);
  }

  function resizeCanvas() {
    const c = $("dots-canvas");
    const dpr = window.devicePixelRatio || 1;
    c.width = Math.max(1, Math.round(c.clientWidth * dpr));
    c.height = Math.max(1, Math.round(c.clientHeight * dpr));
  }

  function drawDots() {
    const f = state.frame;
    const p = state.proj;
    if (!f || !p) {
      return;
    }
    const dots = f.vehicles.dots;
    const bound = f.summary.aoi_bound_slots;
    const g = $("dots");
    const canvas = $("dots-canvas");
    const ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const r = Math.max(Math.min(p.ext * 0.0065, (state.unit || p.ext) * 0.03), 0.5);
    const counter = $("vehicle-count");
    if (dots.length <= SVG_DOTS_MAX) {
      while (state.dotEls.length < dots.length) {
        state.dotEls.push(el("circle", { r: r, class: "vehicle", "stroke-width": r * 0.3 }, g));
      }
      state.dotEls.forEach((c, i) => {
        if (i < dots.length) {
          const d = dots[i];
          c.setAttribute("cx", p.x(d[0]));
          c.setAttribute("cy", p.y(d[1]));
          c.setAttribute("fill-opacity", alpha(d[2], bound).toFixed(2));
          c.setAttribute("display", "inline");
        } else {
          c.setAttribute("display", "none");
        }
      });
      counter.dataset.mode = "svg";
    } else {
      state.dotEls.forEach((c) => c.setAttribute("display", "none"));
      // The SVG is scaled to fit ("meet"): the same transform for the canvas.
      const s = Math.min(canvas.width / p.w, canvas.height / p.h);
      const ox = (canvas.width - p.w * s) / 2;
      const oy = (canvas.height - p.h * s) / 2;
      const rad = Math.max(1.5, r * s * 0.6);
      ctx.fillStyle = "#0d47a1";
      for (const d of dots) {
        ctx.globalAlpha = alpha(d[2], bound);
        ctx.beginPath();
        ctx.arc(ox + p.x(d[0]) * s, oy + p.y(d[1]) * s, rad, 0, 2 * Math.PI);
        ctx.fill();
      }
      ctx.globalAlpha = 1;
      counter.dataset.mode = "canvas";
    }
    counter.dataset.dots = String(dots.length);
    $("vehicle-note").textContent = f.vehicles.sampled
      ? dots.length + " of " + f.vehicles.total + " drawn (sample)"
      : "";
  }

  // ---- the charts ------------------------------------------------------------------------

  function push(series, x) {
    series.push(x === null || x === undefined || !isFinite(x) ? null : x);
    if (series.length > HISTORY) {
      series.shift();
    }
  }

  function chart(canvas, lines) {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
    }
    const ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, w, h);
    let max = 0;
    for (const l of lines) {
      for (const v of l.values) {
        if (v !== null && v > max) {
          max = v;
        }
      }
    }
    max = max > 0 ? max * 1.15 : 1;
    const padL = 38 * dpr, padB = 6 * dpr, padT = 8 * dpr;
    const plotW = w - padL - 6 * dpr, plotH = h - padT - padB;
    ctx.strokeStyle = "#e3e8ee";
    ctx.fillStyle = "#6b7785";
    ctx.font = 10 * dpr + "px DejaVu Sans, sans-serif";
    ctx.lineWidth = 1;
    for (let k = 0; k <= 3; k++) {
      const y = padT + plotH * (1 - k / 3);
      ctx.beginPath();
      ctx.moveTo(padL, y);
      ctx.lineTo(w, y);
      ctx.stroke();
      ctx.fillText(fmt((max * k) / 3, max < 3 ? 2 : 0), 2 * dpr, y + 3 * dpr);
    }
    for (const l of lines) {
      ctx.strokeStyle = l.colour;
      ctx.lineWidth = 2 * dpr;
      ctx.setLineDash(l.dash ? [6 * dpr, 4 * dpr] : []);
      ctx.beginPath();
      let pen = false;
      l.values.forEach((v, i) => {
        if (v === null) {
          pen = false;
          return;
        }
        const x = padL + (plotW * i) / (HISTORY - 1);
        const y = padT + plotH * (1 - v / max);
        if (pen) {
          ctx.lineTo(x, y);
        } else {
          ctx.moveTo(x, y);
          pen = true;
        }
      });
      ctx.stroke();
    }
    ctx.setLineDash([]);
  }

  const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim();

  function drawCharts() {
    const h = state.history;
    chart($("chart-aoi"), [
      { values: h.bound, colour: css("--bound"), dash: true },
      { values: h.aoi, colour: css("--aoi") },
    ]);
    chart($("chart-tt"), [
      { values: h.link, colour: css("--link"), dash: true },
      { values: h.est, colour: css("--est") },
      { values: h.real, colour: css("--real") },
    ]);
  }

  // ---- summary and policy ----------------------------------------------------------------

  function showSummary(s) {
    $("slot").textContent = s.slot;
    $("vehicle-count").textContent = s.vehicles;
    $("aoi").textContent = fmt(s.mean_aoi_slots, 2);
    $("bound").textContent = fmt(s.aoi_bound_slots, 2);
    $("rb").textContent = fmt(100 * s.rb_utilisation, 0) + " %";
    $("rbs").textContent = s.rbs;
    $("arrivals").textContent = s.trips.arrivals;
    $("trip-est").textContent = fmt(s.trips.recent_mean_estimated_travel_time_s, 1) + " s";
    $("trip-real").textContent = fmt(s.trips.recent_mean_realised_travel_time_s, 1) + " s";
    showPolicy(s.policy);
  }

  function showPolicy(p) {
    $("policy").textContent = p.name;
    const rows = [
      ["name", p.name],
      ["kind", p.kind],
      ["algorithm", p.algorithm],
      ["route decoding", p.route_decoding],
      ["fallback", p.fallback],
      ["scheduler", p.scheduler],
      ["file", p.file],
      ["sha-256", p.file_sha256 ? p.file_sha256.slice(0, 16) + "…" : null],
      ["budget", p.budget_ms ? p.budget_ms + " ms" : null],
      ["since", new Date(p.loaded_at_ms).toLocaleString()],
      ["note", p.note],
    ];
    const key = JSON.stringify(rows);
    const dl = $("policy-details");
    if (dl.dataset.key === key) {
      return;
    }
    dl.dataset.key = key;
    dl.replaceChildren();
    for (const [k, v] of rows) {
      if (v === null || v === undefined || v === "") {
        continue;
      }
      const dt = document.createElement("dt");
      dt.textContent = k;
      const dd = document.createElement("dd");
      dd.textContent = v;
      dl.append(dt, dd);
    }
  }

  function onFrame(f) {
    state.frame = f;
    state.frames += 1;
    document.body.dataset.frames = String(state.frames);
    showSummary(f.summary);
    colourLinks();
    markSlowed(f);
    drawDots();
    const h = state.history;
    push(h.aoi, f.summary.mean_aoi_slots);
    push(h.bound, f.summary.aoi_bound_slots);
    push(h.est, f.summary.trips.recent_mean_estimated_travel_time_s);
    push(h.real, f.summary.trips.recent_mean_realised_travel_time_s);
    push(h.link, f.summary.mean_estimated_link_travel_time_s);
    drawCharts();
  }

  function connect() {
    const conn = $("conn");
    const es = new EventSource("/api/v1/events");
    es.addEventListener("open", () => {
      conn.textContent = "live";
      conn.className = "conn on";
    });
    es.addEventListener("error", () => {
      // EventSource reconnects by itself (the server asks for 2 s).
      conn.textContent = "reconnecting…";
      conn.className = "conn off";
    });
    es.addEventListener("frame", (ev) => {
      let f;
      try {
        f = JSON.parse(ev.data);
      } catch (e) {
        console.error("bad frame from /api/v1/events", e);
        return;
      }
      onFrame(f);
    });
  }

  async function start() {
    document.querySelectorAll("input[name=colour]").forEach((r) => {
      r.addEventListener("change", () => {
        state.colour = r.value;
        colourLinks();
      });
    });
    window.addEventListener("resize", () => {
      resizeCanvas();
      drawDots();
      drawCharts();
    });
    try {
      const [net, roads, summary] = await Promise.all([
        getJSON("/api/v1/network"),
        getJSON("/api/v1/roads"),
        getJSON("/api/v1/summary"),
      ]);
      state.net = net;
      // The turns banned out of each link, by arriving link id (for its tooltip).
      state.banned = {};
      for (const t of net.banned_turns || []) (state.banned[t.from] = state.banned[t.from] || []).push(t.to);
      state.roads = roads.roads;
      drawMap();
      showSummary(summary);
      city();
      incidents();
      document.body.dataset.ready = "true";
    } catch (e) {
      console.error("dashboard: could not load the network", e);
      $("conn").textContent = "no data";
      return;
    }
    connect();
  }

  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", start);
  } else {
    start();
  }
})();
