# Production: namespace agdrp (Pod Security "restricted"), the image from your registry pinned
# by tag, JSON logs, and resources for a city-scale cell.  Apply:
#
#   kubectl apply -f my-agdrp-secrets.yaml            # once; see base/secret.example.yaml
#   kubectl apply -k deploy/k8s/overlays/production
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: agdrp
resources:
  - namespace.yaml
  - ../../base
images:
  - name: agdrp
    newName: registry.example.com/agdrp
    newTag: 0.1.0
patches:
  - path: statefulset-patch.yaml
