apiVersion: v1
kind: ServiceAccount
metadata:
  name: agdrp
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/part-of: agdrp
# agdrp never talks to the Kubernetes API.
automountServiceAccountToken: false
