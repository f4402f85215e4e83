# Vehicles (and the load generator) reach the cell here: gRPC on 50051 (HTTP/2 cleartext),
# HTTP on 8080 (dashboard, /api/v1, /metrics, /healthz, /readyz).
apiVersion: v1
kind: Service
metadata:
  name: agdrp
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: base-station
    app.kubernetes.io/part-of: agdrp
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: base-station
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      appProtocol: http
---
# The StatefulSet's governing Service: a stable DNS name per cell pod (agdrp-0.agdrp-headless).
apiVersion: v1
kind: Service
metadata:
  name: agdrp-headless
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: base-station
    app.kubernetes.io/part-of: agdrp
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: base-station
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      appProtocol: http
