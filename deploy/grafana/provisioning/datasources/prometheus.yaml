# Grafana data source for the compose stack: the Prometheus service of deploy/compose.yaml.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: agdrp-prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 5s
