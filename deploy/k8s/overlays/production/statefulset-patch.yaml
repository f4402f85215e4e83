# Strategic-merge patch of the base StatefulSet: a larger cell needs more CPU (docs/BENCHMARKS.md:
# the 10,000-CV city costs ~0.2 ms of slot work per 100 ms slot with travel-time routing, plus
# one Dijkstra per deciding destination) and more memory for its per-vehicle state.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: agdrp
spec:
  template:
    spec:
      containers:
        - name: agdrp
          imagePullPolicy: IfNotPresent
          env:
            - name: AGDRP_LOG
              value: info,agdrp=info
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
