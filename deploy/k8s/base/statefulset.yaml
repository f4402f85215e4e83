# One cell = one pod.  A StatefulSet, not a Deployment: a cell's vehicles, grants and AoI live in
# that process, so two pods must never serve the same cell at once.  A StatefulSet stops the old
# pod before it starts the new one (a Deployment's rolling update would briefly run two cells),
# and gives the cell a stable name (agdrp-0) for its logs, metrics and database rows.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: agdrp
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: base-station
    app.kubernetes.io/part-of: agdrp
spec:
  serviceName: agdrp-headless
  replicas: 1
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: agdrp
      app.kubernetes.io/component: base-station
  template:
    metadata:
      labels:
        app.kubernetes.io/name: agdrp
        app.kubernetes.io/component: base-station
        app.kubernetes.io/part-of: agdrp
    spec:
      serviceAccountName: agdrp
      automountServiceAccountToken: false
      # preStop 5 s + gRPC drain (AGDRP_SHUTDOWN_GRACE_S = 10 s) + HTTP drain (≤ 10 s) + flushing
      # every accepted write to the database: 45 s leaves room; SIGKILL comes only after it.
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: agdrp
          image: agdrp:0.1.0
          imagePullPolicy: IfNotPresent
          args: []
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: http
              containerPort: 8080
              protocol: TCP
          env:
            - name: AGDRP_GRPC
              value: 0.0.0.0:50051
            - name: AGDRP_HTTP
              value: 0.0.0.0:8080
            - name: AGDRP_SCENARIO
              value: /etc/agdrp/scenario/paper.toml
            - name: AGDRP_ROUTER
              value: aoi-aware
            - name: AGDRP_SCHEDULER
              value: round-robin
            - name: AGDRP_SHUTDOWN_GRACE_S
              value: "10"
            - name: AGDRP_LOG_JSON
              value: "true"
            - name: AGDRP_LOG
              value: info
            - name: DATABASE_URL
              valueFrom:
                secretKeyRef:
                  name: agdrp-secrets
                  key: DATABASE_URL
            - name: AGDRP_ADMIN_TOKEN
              valueFrom:
                secretKeyRef:
                  name: agdrp-secrets
                  key: AGDRP_ADMIN_TOKEN
          # grpc.health.v1 on the gRPC port: NOT_SERVING until the first slot, SERVING while the
          # slot clock runs, NOT_SERVING from the start of shutdown or if the clock fails.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          lifecycle:
            # Let the endpoint removal reach every proxy before the server stops accepting.
            preStop:
              exec:
                command: ["sleep", "5"]
          # Sized from docs/BENCHMARKS.md and a measurement: the paper cell (40 CVs, 10 Hz slots)
          # needs a few % of a core (a slot is µs of work) and ~370 MiB resident (measured with the
          # CUDA-linked libtorch loaded; the CPU image maps less).  Requests leave headroom for
          # next-hop bursts and the write queue; the production overlay sizes a city-scale cell.
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: scenario
              mountPath: /etc/agdrp/scenario
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: scenario
          configMap:
            name: agdrp-scenario
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
