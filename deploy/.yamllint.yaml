# yamllint configuration for deploy/ (scripts/deploy-check runs `yamllint -c deploy/.yamllint.yaml deploy`).
extends: default
rules:
  line-length:
    max: 120
  document-start: disable
  truthy:
    allowed-values: ["true", "false"]
    check-keys: false
  comments:
    min-spaces-from-content: 1
  indentation:
    spaces: 2
    indent-sequences: consistent
