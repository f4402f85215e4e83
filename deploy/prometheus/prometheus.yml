# Prometheus for the compose stack (deploy/compose.yaml): scrapes agdrp's HTTP /metrics.
# In Kubernetes the Prometheus Operator uses deploy/k8s/base/podmonitor.yaml instead.
global:
  scrape_interval: 5s
  scrape_timeout: 4s
  evaluation_interval: 15s

rule_files:
  - alerts.yml   # relative to this file: /etc/prometheus/alerts.yml in the container

scrape_configs:
  - job_name: agdrp
    metrics_path: /metrics
    static_configs:
      - targets: ["agdrp:8080"]
        labels:
          cell: compose
  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]
