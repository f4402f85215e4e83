# `agdrp migrate`: brings the database schema up to date, then exits.  Idempotent.  A Job's pod
# template is immutable: before applying a new image, delete the old Job
# (`kubectl -n agdrp delete job agdrp-migrate --ignore-not-found`; docs/DEPLOY.md, "Upgrade").
apiVersion: batch/v1
kind: Job
metadata:
  name: agdrp-migrate
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/component: migrate
    app.kubernetes.io/part-of: agdrp
spec:
  backoffLimit: 4
  activeDeadlineSeconds: 900
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: agdrp
        app.kubernetes.io/component: migrate
        app.kubernetes.io/part-of: agdrp
    spec:
      restartPolicy: Never
      serviceAccountName: agdrp
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: migrate
          image: agdrp:0.1.0
          imagePullPolicy: IfNotPresent
          command: ["agdrp", "migrate"]
          env:
            - name: DATABASE_URL
              valueFrom:
                secretKeyRef:
                  name: agdrp-secrets
                  key: DATABASE_URL
            - name: AGDRP_LOG_JSON
              value: "true"
          resources:
            requests:
              cpu: 100m
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
