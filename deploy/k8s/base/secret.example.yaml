# Example only, NOT a kustomize resource: copy it, fill in real values, and apply it yourself
# (or create agdrp-secrets with your secret manager: External Secrets, Sealed Secrets, ...):
#
#   kubectl -n agdrp create secret generic agdrp-secrets \
#     --from-literal=DATABASE_URL='postgres://agdrp:PASSWORD@postgres.db.svc:5432/agdrp?sslmode=require' \
#     --from-literal=AGDRP_ADMIN_TOKEN="$(openssl rand -hex 32)"
#
# Both keys are required: the StatefulSet and the migrate Job read them with secretKeyRef.
apiVersion: v1
kind: Secret
metadata:
  name: agdrp-secrets
  labels:
    app.kubernetes.io/name: agdrp
    app.kubernetes.io/part-of: agdrp
type: Opaque
stringData:
  DATABASE_URL: postgres://agdrp:CHANGE-ME@postgres.example.internal:5432/agdrp?sslmode=require
  # A placeholder too short to be accepted: the server refuses to start until it is replaced.
  AGDRP_ADMIN_TOKEN: CHANGE-ME
