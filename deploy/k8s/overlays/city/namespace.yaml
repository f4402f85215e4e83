apiVersion: v1
kind: Namespace
metadata:
  name: agdrp-city
  labels:
    app.kubernetes.io/part-of: agdrp
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/audit: restricted
    pod-security.kubernetes.io/warn: restricted
