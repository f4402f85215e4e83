# A city of 4 cells on NATS JetStream (docs/CLUSTER.md): the base cell StatefulSet scaled to 4
# pods whose ordinal is the cell id (AGDRP_CELL from the pod-index label, Kubernetes ≥ 1.28),
# the paper grid split 2x2, and a one-node NATS with JetStream on a volume.  The cells share
# the base's database (DATABASE_URL of Secret agdrp-secrets): each writes and reconciles only
# its own rows.  Apply:
#
#   kubectl apply -f my-agdrp-secrets.yaml -n agdrp-city    # once; see base/secret.example.yaml
#   kubectl apply -k deploy/k8s/overlays/city
#
# For a production city use a 3-node NATS cluster (the official Helm chart, JetStream on,
# replicas 3) and point AGDRP_NATS at it; scale replicas with the plan's cell count.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: agdrp-city
resources:
  - namespace.yaml
  - ../../base
  - nats.yaml
images:
  - name: agdrp
    newName: registry.example.com/agdrp
    newTag: 0.1.0
patches:
  - path: statefulset-patch.yaml
