# Alerts on agdrp's metrics (docs/API.md, "Metrics").  Checked by `promtool check config` via
# prometheus.yml's rule_files in scripts/deploy-check, which also checks every metric named here
# against a live scrape.
groups:
  - name: agdrp
    rules:
      - alert: AgdrpDown
        expr: up{job="agdrp"} == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "agdrp {{ $labels.instance }} is not being scraped"
      - alert: AgdrpSlotOverruns
        expr: increase(agdrp_slot_overruns_total[5m]) > 10
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "agdrp {{ $labels.instance }}: {{ $value }} slot overruns in 5 min (the slot clock is late)"
      - alert: AgdrpAoIAboveBound
        expr: (agdrp_mean_aoi_slots - agdrp_aoi_bound_slots) > 2 and agdrp_attached_vehicles > 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "agdrp {{ $labels.instance }}: mean AoI is {{ $value }} slots above the bound"
      - alert: AgdrpReportsRefused
        expr: >
          sum by (instance) (rate(agdrp_reports_refused_total[5m]))
          / clamp_min(sum by (instance) (rate(agdrp_reports_accepted_total[5m]))
          + sum by (instance) (rate(agdrp_reports_refused_total[5m])), 1e-9) > 0.1
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "agdrp {{ $labels.instance }}: more than 10% of reports refused"
      - alert: AgdrpNextHopSlow
        expr: >
          histogram_quantile(0.99, sum by (instance, le)
          (rate(agdrp_next_hop_duration_seconds_bucket[5m]))) > 0.01
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "agdrp {{ $labels.instance }}: next-hop p99 above 10 ms"
      - alert: AgdrpStoreLostWrites
        expr: increase(agdrp_store_lost_total[10m]) > 0
        labels:
          severity: critical
        annotations:
          summary: >-
            agdrp {{ $labels.instance }} lost accepted {{ $labels.kind }} rows:
            the database refused them or was unreachable through every retry
      - alert: AgdrpCellNatsDown
        expr: agdrp_cluster_nats_connected == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: >-
            agdrp cell {{ $labels.instance }} has no NATS connection: it routes on ageing
            estimates of the other cells and hands no vehicle over (docs/CLUSTER.md "Faults")
      - alert: AgdrpCellPeerDead
        expr: agdrp_cluster_peer_alive == 0
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: >-
            agdrp {{ $labels.instance }} has not heard cell {{ $labels.cell }} for 2 minutes:
            its vehicles re-home to its neighbours, its roads' estimates age
      - alert: AgdrpHandoversFailing
        expr: >
          sum by (instance) (rate(agdrp_handovers_total{direction="out",outcome!="ok"}[10m]))
          > 0.1 * clamp_min(sum by (instance) (rate(agdrp_handovers_total{direction="out"}[10m])), 1e-9)
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "agdrp {{ $labels.instance }}: more than 10% of handovers out did not happen"
