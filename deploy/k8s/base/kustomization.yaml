# agdrp: one base-station cell.  Render: `kubectl kustomize deploy/k8s/base` (or
# deploy/tools/kustomize_lite.py, which scripts/deploy-check uses where kubectl is absent).
# Not applied directly: the overlays (deploy/k8s/overlays/*) set the namespace and the image.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - serviceaccount.yaml
  - statefulset.yaml
  - service.yaml
  - podmonitor.yaml
  - migrate-job.yaml
# The scenario the cell serves.  kustomize cannot read files outside this directory, so
# scenario/paper.toml is a copy of scenarios/paper.toml (scripts/deploy-check fails if they differ).
# The generated name carries a content hash: editing the scenario rolls the pod.
configMapGenerator:
  - name: agdrp-scenario
    files:
      - scenario/paper.toml
# secret.example.yaml is deliberately not a resource: create the Secret agdrp-secrets yourself
# (docs/DEPLOY.md, "Secrets").
