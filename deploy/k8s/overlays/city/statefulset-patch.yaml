# Strategic-merge patch of the base StatefulSet: 4 cells of one city.  Pods start in parallel
# (cells do not wait for each other; each joins NATS on its own), and each advertises its
# stable DNS name in the headless Service, which the others give its vehicles.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: agdrp
spec:
  replicas: 4
  podManagementPolicy: Parallel
  template:
    spec:
      containers:
        - name: agdrp
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: AGDRP_CELL
              valueFrom:
                fieldRef:
                  fieldPath: metadata.labels['apps.kubernetes.io/pod-index']
            - name: AGDRP_CELLS
              value: 2x2
            - name: AGDRP_NATS
              value: nats://nats:4222
            - name: AGDRP_CLUSTER_NAME
              value: agdrp
            - name: AGDRP_ADVERTISE
              value: $(POD_NAME).agdrp-headless:50051
