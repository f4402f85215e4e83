#!/usr/bin/env python3
"""Render a kustomization without a kustomize binary: the subset deploy/k8s uses.

    python3 deploy/tools/kustomize_lite.py DIR        # multi-document YAML on stdout

scripts/deploy-check uses it so that the manifests can be rendered and validated on a machine
with neither kustomize nor kubectl; where `kubectl kustomize` exists, deploy-check renders with
both and fails if they disagree.  Supported (anything else is an error naming the key):

- resources: files and directories (a directory is a kustomization, rendered recursively);
- configMapGenerator / secretGenerator: files ([key=]path) and literals (key=value), with the
  content-hash name suffix computed as kustomize does, and references to the generated name in
  pod specs (volumes, env valueFrom, envFrom) rewritten; generatorOptions.disableNameSuffixHash;
- namespace: set on every namespaced resource;
- images: name -> newName / newTag / digest on containers and initContainers;
- patches: `path:` strategic-merge patches, matched by apiVersion/kind/metadata.name; lists of
  containers, initContainers, volumes, env, ports and volumeMounts merge by their key, other lists
  are replaced.  `$patch` directives and JSON 6902 patches are not supported.
"""
import base64
import copy
import hashlib
import json
import os
import sys

import yaml

SUPPORTED = {
    "apiVersion", "kind", "resources", "namespace", "images", "patches",
    "configMapGenerator", "secretGenerator", "generatorOptions",
}
CLUSTER_SCOPED = {
    "Namespace", "ClusterRole", "ClusterRoleBinding", "CustomResourceDefinition",
    "PersistentVolume", "StorageClass", "PriorityClass", "IngressClass",
    "ValidatingWebhookConfiguration", "MutatingWebhookConfiguration",
}
MERGE_KEYS = {
    "containers": "name", "initContainers": "name", "volumes": "name", "env": "name",
    "imagePullSecrets": "name", "ports": "containerPort", "volumeMounts": "mountPath",
}


class RenderError(Exception):
    pass


def load_docs(path):
    with open(path, encoding="utf-8") as f:
        return [d for d in yaml.safe_load_all(f) if d is not None]


def go_json(value):
    """json.Marshal of a map[string]interface{}: sorted keys, no spaces, HTML-escaped."""
    s = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    for a, b in (("&", "\\u0026"), ("<", "\\u003c"), (">", "\\u003e"),
                 ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        s = s.replace(a, b)
    return s


def name_hash(obj):
    """kustomize's ConfigMap/Secret hash (api/hasher): sha256 of the encoded object, first 10
    hex digits with 0, 1, 3, a, e replaced by g, h, k, m, t.

    kustomize v5 looks the name up as `yaml.Lookup("metadata/name")`, a single field that never
    exists, so the name it hashes is always "" (checked against kubectl 1.32 / kustomize v5.5:
    `literals: [a=b]` gives t-4h2mbtbbt6).  Only the data, kind (and a Secret's type) count."""
    m = {"kind": obj["kind"], "name": "", "data": obj.get("data", {})}
    if obj["kind"] == "Secret":
        m["type"] = obj.get("type", "Opaque")
    if obj.get("binaryData"):
        m["binaryData"] = obj["binaryData"]
    if "immutable" in obj:
        m["immutable"] = obj["immutable"]
    h = hashlib.sha256(go_json(m).encode("utf-8")).hexdigest()[:10]
    return h.translate(str.maketrans("013ae", "ghkmt"))


def generate(kdir, spec, kind, options):
    unknown = set(spec) - {"name", "files", "literals", "options", "type"}
    if unknown:
        raise RenderError(f"{kdir}: {kind} generator {spec.get('name')}: unsupported keys {sorted(unknown)}")
    data = {}
    for entry in spec.get("files", []):
        key, _, path = entry.rpartition("=")
        key = key or os.path.basename(path)
        full = os.path.normpath(os.path.join(kdir, path))
        if os.path.relpath(full, kdir).startswith(".."):
            raise RenderError(f"{kdir}: {path} is outside the kustomization directory (kustomize refuses it)")
        with open(full, encoding="utf-8") as f:
            data[key] = f.read()
    for entry in spec.get("literals", []):
        key, sep, value = entry.partition("=")
        if not sep:
            raise RenderError(f"{kdir}: literal {entry!r} is not key=value")
        data[key] = value
    obj = {"apiVersion": "v1", "kind": kind, "metadata": {"name": spec["name"]}}
    if kind == "Secret":
        obj["type"] = spec.get("type", "Opaque")
        obj["data"] = {k: base64.b64encode(v.encode()).decode() for k, v in data.items()}
    else:
        obj["data"] = data
    opts = {**options, **spec.get("options", {})}
    if opts.get("labels"):
        obj["metadata"]["labels"] = dict(opts["labels"])
    if opts.get("annotations"):
        obj["metadata"]["annotations"] = dict(opts["annotations"])
    renamed = None
    if not opts.get("disableNameSuffixHash", False):
        renamed = f"{spec['name']}-{name_hash(obj)}"
        obj["metadata"]["name"] = renamed
    return obj, renamed


def smp(base, patch, field=None):
    """Strategic-merge `patch` into `base` (the subset described in the module doc)."""
    if isinstance(base, dict) and isinstance(patch, dict):
        if any(isinstance(k, str) and k.startswith("$") for k in patch):
            raise RenderError(f"patch directive {sorted(k for k in patch if k.startswith('$'))} is not supported")
        out = dict(base)
        for k, v in patch.items():
            if v is None:
                out.pop(k, None)
            elif k in out:
                out[k] = smp(out[k], v, k)
            else:
                out[k] = copy.deepcopy(v)
        return out
    if isinstance(base, list) and isinstance(patch, list) and field in MERGE_KEYS:
        # As kustomize orders it: the patch's items first (merged into their base item, if
        # any), then the base items the patch does not name, in base order.
        key = MERGE_KEYS[field]
        named = {item.get(key) for item in patch}
        out = []
        for item in patch:
            match = next((b for b in base if isinstance(b, dict) and b.get(key) == item.get(key)), None)
            out.append(smp(match, item, None) if match is not None else copy.deepcopy(item))
        out.extend(copy.deepcopy(b) for b in base if not (isinstance(b, dict) and b.get(key) in named))
        return out
    return copy.deepcopy(patch)


def pod_specs(obj):
    spec = obj.get("spec") or {}
    kind = obj.get("kind")
    if kind == "Pod":
        yield spec
    elif kind == "CronJob":
        yield spec.get("jobTemplate", {}).get("spec", {}).get("template", {}).get("spec", {})
    elif "template" in spec:
        yield spec["template"].get("spec", {})


def containers(pod):
    for key in ("initContainers", "containers"):
        yield from pod.get(key) or []


def rename_refs(objs, renames):
    """Point pod-spec references of generated ConfigMaps/Secrets at their hashed names."""
    def fix(ref, kind, field="name"):
        if ref and ref.get(field) in renames.get(kind, {}):
            ref[field] = renames[kind][ref[field]]
    for obj in objs:
        for pod in pod_specs(obj):
            for vol in pod.get("volumes") or []:
                fix(vol.get("configMap"), "ConfigMap")
                fix(vol.get("secret"), "Secret", "secretName")
                for src in (vol.get("projected") or {}).get("sources") or []:
                    fix(src.get("configMap"), "ConfigMap")
                    fix(src.get("secret"), "Secret")
            for c in containers(pod):
                for e in c.get("env") or []:
                    vf = e.get("valueFrom") or {}
                    fix(vf.get("configMapKeyRef"), "ConfigMap")
                    fix(vf.get("secretKeyRef"), "Secret")
                for e in c.get("envFrom") or []:
                    fix(e.get("configMapRef"), "ConfigMap")
                    fix(e.get("secretRef"), "Secret")


def set_image(image, rule):
    name, tag, digest = image, None, None
    if "@" in name:
        name, digest = name.split("@", 1)
    slash = name.rfind("/")
    if ":" in name[slash + 1:]:
        name, tag = name.rsplit(":", 1)
    if name != rule["name"]:
        return image
    name = rule.get("newName", name)
    if "digest" in rule:
        return f"{name}@{rule['digest']}"
    tag = rule.get("newTag", tag)
    out = name + (f":{tag}" if tag else "")
    return out + (f"@{digest}" if digest and "newTag" not in rule else "")


def render(kdir):
    kdir = os.path.abspath(kdir)
    kfile = next((os.path.join(kdir, n) for n in ("kustomization.yaml", "kustomization.yml", "Kustomization")
                  if os.path.isfile(os.path.join(kdir, n))), None)
    if kfile is None:
        raise RenderError(f"{kdir}: no kustomization.yaml")
    k = load_docs(kfile)[0]
    unknown = set(k) - SUPPORTED
    if unknown:
        raise RenderError(f"{kfile}: unsupported kustomization keys {sorted(unknown)} (deploy/tools/kustomize_lite.py)")
    objs = []
    for res in k.get("resources", []):
        path = os.path.normpath(os.path.join(kdir, res))
        if os.path.isdir(path):
            objs.extend(render(path))
        elif os.path.isfile(path):
            objs.extend(load_docs(path))
        else:
            raise RenderError(f"{kfile}: resource {res} does not exist")
    renames = {"ConfigMap": {}, "Secret": {}}
    options = k.get("generatorOptions", {})
    for kind, key in (("ConfigMap", "configMapGenerator"), ("Secret", "secretGenerator")):
        for spec in k.get(key, []):
            obj, renamed = generate(kdir, spec, kind, options)
            objs.append(obj)
            if renamed:
                renames[kind][spec["name"]] = renamed
    for patch in k.get("patches", []):
        if set(patch) != {"path"}:
            raise RenderError(f"{kfile}: only `patches: - path: FILE` is supported, got {patch}")
        for p in load_docs(os.path.join(kdir, patch["path"])):
            ident = (p.get("apiVersion"), p.get("kind"), p["metadata"]["name"])
            hits = [i for i, o in enumerate(objs)
                    if (o.get("apiVersion"), o.get("kind"), o["metadata"]["name"]) == ident]
            if len(hits) != 1:
                raise RenderError(f"{kfile}: patch {patch['path']} matches {len(hits)} resources for {ident}")
            objs[hits[0]] = smp(objs[hits[0]], p)
    if "namespace" in k:
        for o in objs:
            if o.get("kind") not in CLUSTER_SCOPED:
                o.setdefault("metadata", {})["namespace"] = k["namespace"]
    for rule in k.get("images", []):
        for o in objs:
            for pod in pod_specs(o):
                for c in containers(pod):
                    if "image" in c:
                        c["image"] = set_image(c["image"], rule)
    rename_refs(objs, renames)
    return objs


def main(argv):
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        objs = render(argv[1])
    except (RenderError, OSError, yaml.YAMLError, KeyError) as e:
        print(f"kustomize_lite: ERROR: {e}", file=sys.stderr)
        return 1
    sys.stdout.write(yaml.safe_dump_all(objs, sort_keys=True, allow_unicode=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
