# Prometheus Operator (monitoring.coreos.com/v1): scrape every cell pod's /metrics.  Needs the
# operator's CRDs; without them, drop this resource and use the pod annotations of your scraper.
apiVersion: monitoring.coreos.com/v1
kind: PodMonitor
metadata:
  name: agdrp
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/part-of: agdrp
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: agdrp
      app.kubernetes.io/component: base-station
  podMetricsEndpoints:
    - port: http
      path: /metrics
      interval: 5s
      scrapeTimeout: 4s
      relabelings:
        - sourceLabels: [__meta_kubernetes_pod_name]
          targetLabel: cell
