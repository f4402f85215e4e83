# Loads deploy/grafana/agdrp.json, mounted at /var/lib/grafana/dashboards by deploy/compose.yaml.
apiVersion: 1
providers:
  - name: agdrp
    folder: agdrp
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 30
    options:
      path: /var/lib/grafana/dashboards
      foldersFromFilesStructure: false
