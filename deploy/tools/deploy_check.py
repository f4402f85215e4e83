#!/usr/bin/env python3
"""Offline validation of deploy/ (run by scripts/deploy-check, which provides the tools venv).

    deploy_check.py --bin target/debug/agdrp

Every check prints one line, `ok`, `WARN` or `FAIL` and what it looked at; the run fails if any
check failed, naming each.  WARN is for things other work has not delivered yet (a subcommand the
manifests call that the binary does not have); AGDRP_DEPLOY_CHECK_STRICT=1 makes them failures.
"""
import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

import jsonschema
import kubernetes_validate
import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DEPLOY = os.path.join(ROOT, "deploy")
sys.path.insert(0, os.path.join(DEPLOY, "tools"))
import kustomize_lite  # noqa: E402

# Kubernetes versions the manifests must validate against: the oldest with GA gRPC probes that
# kubernetes-validate still ships, and the newest it ships.
K8S_VERSIONS = ["1.29.0", "1.37.0"]
CRD_SCHEMAS = {
    ("monitoring.coreos.com/v1", "PodMonitor"): "deploy/k8s/schemas/podmonitor-monitoring.coreos.com-v1.json",
}
# Env vars other work adds; their absence from `serve --help` is a WARN, not a FAIL.
PENDING_ENV = {"DATABASE_URL", "AGDRP_ADMIN_TOKEN"}
OVERLAYS = ["deploy/k8s/base", "deploy/k8s/overlays/production", "deploy/k8s/overlays/city"]

failures = []
warnings = []
STRICT = os.environ.get("AGDRP_DEPLOY_CHECK_STRICT") == "1"


def ok(msg):
    print(f"  ok    {msg}")


def fail(msg):
    failures.append(msg)
    print(f"  FAIL  {msg}")


def warn(msg):
    if STRICT:
        fail(msg + " (AGDRP_DEPLOY_CHECK_STRICT=1)")
        return
    warnings.append(msg)
    print(f"  WARN  {msg}")


def check(cond, good, bad):
    (ok if cond else fail)(good if cond else bad)
    return cond


def section(title):
    print(f"\n---- {title} ----")


def rel(p):
    return os.path.relpath(p, ROOT)


def run(cmd, **kw):
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, **kw)


# --------------------------------------------------------------------------------------------
# The binary's CLI: flags and env vars


class Cli:
    def __init__(self, binary):
        self.binary = binary
        r = run([binary, "serve", "--help"], timeout=60)
        if r.returncode != 0:
            raise SystemExit(f"deploy-check: `{binary} serve --help` failed: {r.stderr.strip()}")
        self.serve_help = r.stdout
        self.serve_env = set(re.findall(r"\[env: ([A-Z0-9_]+)=", r.stdout))
        self.serve_flags = set(re.findall(r"^\s+(?:-\w, )?--([a-z0-9-]+)", r.stdout, re.M)) - {"help", "version"}
        self.subcommands = {}
        # Variables the code reads itself (AGDRP_LOG, AGDRP_ADMIN_TOKEN, ...) or as clap `env`.
        self.source_env = set()
        for d, _, files in os.walk(os.path.join(ROOT, "src")):
            for f in files:
                if f.endswith(".rs"):
                    with open(os.path.join(d, f), encoding="utf-8", errors="replace") as fh:
                        self.source_env |= set(re.findall(
                            r'(?:env::var(?:_os)?\(|try_from_env\(|env = )"((?:AGDRP_|DATABASE_URL)[A-Z0-9_]*)"',
                            fh.read()))
        self.known_env = self.serve_env | self.source_env

    def sub_help(self, name):
        if name not in self.subcommands:
            r = run([self.binary, name, "--help"], timeout=60)
            self.subcommands[name] = r.stdout if r.returncode == 0 else None
        return self.subcommands[name]


def check_env_names(where, names, cli):
    for name in sorted(names):
        if name in cli.known_env:
            continue
        if name in PENDING_ENV:
            warn(f"{where}: sets {name}, which neither `agdrp serve --help` nor src/ knows yet (persistence pending?)")
        elif name.startswith("AGDRP_") or name == "DATABASE_URL":
            fail(f"{where}: sets {name}, which agdrp does not read (known: {', '.join(sorted(cli.known_env))})")
    ok(f"{where}: environment names checked against `agdrp serve --help` and src/ ({len(names)} set)")


def check_subcommand(where, argv, cli):
    """argv = ['agdrp', 'migrate', '--flag', ...]: the subcommand and its flags must exist."""
    if len(argv) < 2 or argv[0] != "agdrp":
        fail(f"{where}: command {argv} does not start with `agdrp SUBCOMMAND`")
        return
    help_text = cli.sub_help(argv[1])
    if help_text is None:
        warn(f"{where}: `agdrp {argv[1]}` does not exist in this binary yet (its issue has not landed?)")
        return
    flags = [a[2:].split("=")[0] for a in argv[2:] if a.startswith("--")]
    missing = [f for f in flags if not re.search(rf"--{re.escape(f)}\b", help_text)]
    check(not missing, f"{where}: `agdrp {argv[1]}` and its flags {flags} exist",
          f"{where}: `agdrp {argv[1]}` has no flag(s) {missing} (see `agdrp {argv[1]} --help`)")


# --------------------------------------------------------------------------------------------
# yamllint


def check_yamllint(yamllint):
    section("yamllint (deploy/)")
    r = run([yamllint, "-f", "parsable", "-c", "deploy/.yamllint.yaml", "deploy"])
    if r.returncode == 0:
        files = [os.path.join(d, f) for d, _, fs in os.walk(DEPLOY) for f in fs if f.endswith((".yaml", ".yml"))]
        ok(f"yamllint: {len(files)} YAML files clean")
    else:
        fail("yamllint found problems:\n" + (r.stdout + r.stderr).rstrip())


# --------------------------------------------------------------------------------------------
# Kubernetes


def render(kdir):
    objs = kustomize_lite.render(os.path.join(ROOT, kdir))
    kubectl = shutil.which("kubectl")
    if kubectl:
        r = run([kubectl, "kustomize", kdir], timeout=120)
        if r.returncode != 0:
            fail(f"`kubectl kustomize {kdir}` failed: {r.stderr.strip()}")
        else:
            def key(o):
                return (o.get("kind"), o["metadata"].get("namespace", ""), o["metadata"]["name"])
            theirs = sorted(yaml.safe_load_all(r.stdout), key=key)
            ours = sorted(objs, key=key)
            if theirs == ours:
                ok(f"{kdir}: deploy/tools/kustomize_lite.py renders exactly what `kubectl kustomize` does "
                   f"({len(ours)} resources)")
            else:
                a, b = {key(o): o for o in ours}, {key(o): o for o in theirs}
                diff = sorted(set(a) ^ set(b)) or [k for k in a if a[k] != b.get(k)]
                fail(f"{kdir}: kustomize_lite.py and `kubectl kustomize` disagree on {diff}")
    else:
        ok(f"{kdir}: rendered by deploy/tools/kustomize_lite.py ({len(objs)} resources; "
           "no kubectl here to cross-check)")
    return objs


def validate_k8s(where, objs):
    for obj in objs:
        ident = f"{obj.get('kind')}/{obj.get('metadata', {}).get('name')}"
        crd = CRD_SCHEMAS.get((obj.get("apiVersion"), obj.get("kind")))
        if crd:
            with open(os.path.join(ROOT, crd), encoding="utf-8") as f:
                schema = json.load(f)
            errors = sorted(jsonschema.Draft7Validator(schema).iter_errors(obj), key=lambda e: list(e.path))
            if errors:
                for e in errors:
                    fail(f"{where}: {ident} against {crd}: {'/'.join(map(str, e.path))}: {e.message}")
            else:
                ok(f"{where}: {ident} valid against {crd} (CRD: our strict subset schema)")
            continue
        bad = False
        for version in K8S_VERSIONS:
            try:
                kubernetes_validate.validate(obj, version, strict=True)
            except kubernetes_validate.SchemaNotFoundError:
                fail(f"{where}: {ident}: no Kubernetes {version} schema for {obj.get('apiVersion')} "
                     f"{obj.get('kind')} (add a schema to CRD_SCHEMAS in deploy/tools/deploy_check.py)")
                bad = True
            except kubernetes_validate.ValidationError as e:
                path = "/".join(str(p) for p in getattr(e, "absolute_path", getattr(e, "path", [])))
                msg = getattr(e, "message", str(e).splitlines()[0])
                fail(f"{where}: {ident} invalid for Kubernetes {version}: {path}: {msg}")
                bad = True
        if not bad:
            ok(f"{where}: {ident} valid (strict) for Kubernetes {', '.join(K8S_VERSIONS)}")


def pod_template(obj):
    spec = obj.get("spec", {})
    return spec.get("template", {})


def duration_s(v):
    return float(v)


def check_workloads(where, objs, cli, dockerfile_uid, secret_example):
    by_kind = {}
    for o in objs:
        by_kind.setdefault(o["kind"], []).append(o)
    # The cell workload is the one running the agdrp container (a city also runs NATS).
    sts = [o for o in by_kind.get("StatefulSet", []) + by_kind.get("Deployment", [])
           if any(c["name"] == "agdrp" for c in pod_template(o).get("spec", {}).get("containers", []))]
    if not check(len(sts) == 1, f"{where}: one cell workload ({sts[0]['kind'] if sts else '-'})",
                 f"{where}: expected one StatefulSet/Deployment for the cell, found {len(sts)}"):
        return
    w = sts[0]
    tpl = pod_template(w)
    pod = tpl["spec"]
    c = next((c for c in pod["containers"] if c["name"] == "agdrp"), None)
    if not check(c is not None, f"{where}: container agdrp present", f"{where}: no container named agdrp"):
        return
    env = {e["name"]: e for e in c.get("env", [])}
    check_env_names(f"{where} {w['kind']}/agdrp", set(env), cli)
    ports = {p["name"]: p["containerPort"] for p in c.get("ports", [])}

    def env_port(name):
        v = env.get(name, {}).get("value", "")
        host, _, port = v.rpartition(":")
        return host, int(port) if port.isdigit() else None

    for var, pname in (("AGDRP_GRPC", "grpc"), ("AGDRP_HTTP", "http")):
        host, port = env_port(var)
        check(host in ("0.0.0.0", "[::]") and port == ports.get(pname),
              f"{where}: {var}={host}:{port} listens on all interfaces at containerPort {pname}",
              f"{where}: {var} must be 0.0.0.0:<containerPort {pname}={ports.get(pname)}>, got {host}:{port}")
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        p = c.get(probe)
        check(p is not None and "grpc" in p and p["grpc"].get("port") == ports.get("grpc"),
              f"{where}: {probe} is a gRPC health probe on port {ports.get('grpc')}",
              f"{where}: {probe} must be `grpc: {{port: {ports.get('grpc')}}}` (grpc.health.v1), got {p}")
    grace = float(env.get("AGDRP_SHUTDOWN_GRACE_S", {}).get("value", "5"))
    prestop = 0.0
    cmd = c.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
    if cmd[:1] == ["sleep"]:
        prestop = float(cmd[1])
    tgp = pod.get("terminationGracePeriodSeconds", 30)
    need = prestop + 2 * grace + 5
    check(tgp >= need,
          f"{where}: terminationGracePeriodSeconds {tgp} s ≥ preStop {prestop:g} s + gRPC and HTTP drain "
          f"2×{grace:g} s + 5 s to flush",
          f"{where}: terminationGracePeriodSeconds {tgp} s < preStop {prestop:g} + 2×AGDRP_SHUTDOWN_GRACE_S "
          f"{grace:g} + 5 s: SIGKILL would cut the drain and lose accepted writes")
    sc = {**pod.get("securityContext", {}), **c.get("securityContext", {})}
    check(sc.get("runAsNonRoot") is True and sc.get("runAsUser") == dockerfile_uid
          and sc.get("allowPrivilegeEscalation") is False and sc.get("capabilities", {}).get("drop") == ["ALL"],
          f"{where}: non-root (uid {dockerfile_uid}, as the Dockerfile's USER), no privilege escalation, no capabilities",
          f"{where}: securityContext must be runAsNonRoot, runAsUser {dockerfile_uid} (the Dockerfile's USER), "
          f"allowPrivilegeEscalation false, drop ALL; got {sc}")
    res = c.get("resources", {})
    check(res.get("requests", {}).get("cpu") and res.get("requests", {}).get("memory")
          and res.get("limits", {}).get("memory"),
          f"{where}: resources {res}", f"{where}: the agdrp container needs cpu/memory requests and a memory limit")
    labels = tpl.get("metadata", {}).get("labels", {})
    sel = w["spec"]["selector"]["matchLabels"]
    check(all(labels.get(k) == v for k, v in sel.items()), f"{where}: selector matches the pod labels",
          f"{where}: selector {sel} does not match pod labels {labels}")
    if w["kind"] == "StatefulSet":
        svc_names = {s["metadata"]["name"]: s for s in by_kind.get("Service", [])}
        hs = svc_names.get(w["spec"].get("serviceName"))
        check(hs is not None and hs["spec"].get("clusterIP") == "None",
              f"{where}: serviceName {w['spec'].get('serviceName')} is a headless Service",
              f"{where}: StatefulSet serviceName {w['spec'].get('serviceName')} must name a headless Service")
    cell_services = [s for s in by_kind.get("Service", [])
                     if s["spec"]["selector"].get("app.kubernetes.io/name") == "agdrp"]
    check_city(where, objs, w, env, ports)
    for s in cell_services:
        sname = s["metadata"]["name"]
        check(all(s["spec"]["selector"].get(k) == labels.get(k) for k in s["spec"]["selector"]),
              f"{where}: Service/{sname} selects the cell pod",
              f"{where}: Service/{sname} selector {s['spec']['selector']} does not match {labels}")
        for p in s["spec"]["ports"]:
            tp = p.get("targetPort")
            check(tp in ports or tp in ports.values(), f"{where}: Service/{sname} port {p['name']} → {tp}",
                  f"{where}: Service/{sname} targetPort {tp} is not a container port ({ports})")
    for pm in by_kind.get("PodMonitor", []):
        eps = pm["spec"]["podMetricsEndpoints"]
        check(all(e.get("port") in ports and e.get("path") == "/metrics" for e in eps)
              and all(labels.get(k) == v for k, v in pm["spec"]["selector"]["matchLabels"].items()),
              f"{where}: PodMonitor/{pm['metadata']['name']} scrapes port http /metrics of the cell pod",
              f"{where}: PodMonitor/{pm['metadata']['name']} must select the cell pod and scrape a named "
              f"container port at /metrics; ports are {ports}")
    # Secrets referenced must match the example's name and keys.
    refs = []
    for o in objs:
        for cont in pod_template(o).get("spec", {}).get("containers", []):
            for e in cont.get("env", []):
                r = e.get("valueFrom", {}).get("secretKeyRef")
                if r:
                    refs.append((o["kind"], r["name"], r["key"]))
    ex_name = secret_example["metadata"]["name"]
    ex_keys = set(secret_example.get("stringData", {})) | set(secret_example.get("data", {}))
    bad = [r for r in refs if r[1] != ex_name or r[2] not in ex_keys]
    check(refs and not bad, f"{where}: every secretKeyRef ({len(refs)}) names a key of Secret/{ex_name} "
                            "in base/secret.example.yaml",
          f"{where}: secretKeyRefs {bad} are not in base/secret.example.yaml ({ex_name}: {sorted(ex_keys)})")
    jobs = by_kind.get("Job", [])
    if check(len(jobs) == 1, f"{where}: a migrate Job", f"{where}: expected one migrate Job, found {len(jobs)}"):
        jc = pod_template(jobs[0])["spec"]["containers"][0]
        check(jc.get("image") == c.get("image"), f"{where}: the migrate Job runs the server's image {c.get('image')}",
              f"{where}: migrate Job image {jc.get('image')} differs from the server's {c.get('image')}")
        check_subcommand(f"{where} Job/{jobs[0]['metadata']['name']}", jc.get("command", []) + jc.get("args", []), cli)
    cms = [o for o in by_kind.get("ConfigMap", []) if o["metadata"]["name"].startswith("agdrp-scenario")]
    if check(len(cms) == 1, f"{where}: scenario ConfigMap {cms[0]['metadata']['name'] if cms else ''}",
             f"{where}: expected one agdrp-scenario ConfigMap"):
        mount = next((m for m in c.get("volumeMounts", []) if m["mountPath"] == "/etc/agdrp/scenario"), None)
        scen = env.get("AGDRP_SCENARIO", {}).get("value", "")
        key = os.path.basename(scen)
        check(mount is not None and scen.startswith("/etc/agdrp/scenario/") and key in cms[0]["data"],
              f"{where}: AGDRP_SCENARIO={scen} is a key of the mounted scenario ConfigMap",
              f"{where}: AGDRP_SCENARIO={scen} must be /etc/agdrp/scenario/<key of the scenario ConfigMap>")


def check_city(where, objs, cells, env, ports):
    """A city overlay (AGDRP_NATS set): the cell id is the pod ordinal, the NATS URL names a
    Service in front of a JetStream NATS, the plan has as many cells as there are replicas."""
    nats = env.get("AGDRP_NATS", {}).get("value")
    if not nats:
        return
    cell = env.get("AGDRP_CELL", {}).get("valueFrom", {}).get("fieldRef", {}).get("fieldPath")
    check(cell == "metadata.labels['apps.kubernetes.io/pod-index']",
          f"{where}: AGDRP_CELL is the pod ordinal (pod-index label)",
          f"{where}: AGDRP_CELL must come from the pod-index label, got {cell}")
    plan = env.get("AGDRP_CELLS", {}).get("value", "")
    m = re.fullmatch(r"(\d+)[xX](\d+)", plan)
    n = int(m.group(1)) * int(m.group(2)) if m else None
    replicas = cells["spec"].get("replicas", 1)
    check(n is None or n == replicas, f"{where}: {replicas} cell pods for the {plan} plan",
          f"{where}: AGDRP_CELLS={plan} has {n} cells but the StatefulSet runs {replicas} pods")
    host = re.sub(r"^nats://", "", nats).split(":")[0]
    svcs = {s["metadata"]["name"]: s for s in objs if s["kind"] == "Service"}
    svc = svcs.get(host)
    nats_sts = [o for o in objs if o["kind"] == "StatefulSet"
                and svc is not None
                and all(pod_template(o).get("metadata", {}).get("labels", {}).get(k) == v
                        for k, v in svc["spec"]["selector"].items())]
    args = [a for o in nats_sts for c in pod_template(o)["spec"]["containers"] for a in c.get("args", [])]
    check(svc is not None and nats_sts and "-js" in args,
          f"{where}: AGDRP_NATS={nats} is Service/{host} in front of a JetStream NATS StatefulSet",
          f"{where}: AGDRP_NATS={nats} must name a Service selecting a NATS StatefulSet run with -js")
    adv = env.get("AGDRP_ADVERTISE", {}).get("value", "")
    check(adv.endswith(f".{cells['spec'].get('serviceName')}:{ports.get('grpc')}"),
          f"{where}: each cell advertises its stable name in the headless Service ({adv})",
          f"{where}: AGDRP_ADVERTISE={adv} must be $(POD_NAME).{cells['spec'].get('serviceName')}:{ports.get('grpc')}")


def check_kubernetes(cli, dockerfile_uid):
    section("Kubernetes (deploy/k8s)")
    src = os.path.join(ROOT, "scenarios/paper.toml")
    copy = os.path.join(DEPLOY, "k8s/base/scenario/paper.toml")
    with open(src, "rb") as a, open(copy, "rb") as b:
        check(a.read() == b.read(), "deploy/k8s/base/scenario/paper.toml is identical to scenarios/paper.toml",
              "deploy/k8s/base/scenario/paper.toml differs from scenarios/paper.toml: "
              "cp scenarios/paper.toml deploy/k8s/base/scenario/paper.toml")
    secret_file = os.path.join(DEPLOY, "k8s/base/secret.example.yaml")
    secret_example = kustomize_lite.load_docs(secret_file)[0]
    validate_k8s("base/secret.example.yaml", [secret_example])
    for kdir in OVERLAYS:
        try:
            objs = render(kdir)
        except kustomize_lite.RenderError as e:
            fail(f"rendering {kdir}: {e}")
            continue
        validate_k8s(kdir, objs)
        check_workloads(kdir, objs, cli, dockerfile_uid, secret_example)


# --------------------------------------------------------------------------------------------
# Prometheus and Grafana

PROMQL_WORDS = {
    "sum", "min", "max", "avg", "group", "stddev", "stdvar", "count", "count_values", "bottomk", "topk",
    "quantile", "by", "without", "on", "ignoring", "group_left", "group_right", "and", "or", "unless",
    "offset", "bool", "inf", "nan", "atan2", "le", "start", "end",
}


def metric_names(expr):
    """The metric names a PromQL expression selects."""
    e = re.sub(r'"(?:[^"\\]|\\.)*"', '""', expr)
    e = re.sub(r"\{[^}]*\}", " ", e)
    e = re.sub(r"\[[^\]]*\]", " ", e)
    e = re.sub(r"\b(by|without|on|ignoring|group_left|group_right)\s*\([^)]*\)", " ", e)
    names = set()
    for m in re.finditer(r"(?<![\w$.])([a-zA-Z_:][a-zA-Z0-9_:]*)\b(\s*\()?", e):
        word, call = m.group(1), m.group(2)
        if call or word.lower() in PROMQL_WORDS:
            continue
        names.add(word)
    return names


def grouping_labels(expr):
    labels = set()
    for m in re.finditer(r"\b(?:by|without)\s*\(([^)]*)\)", expr):
        labels |= {x.strip() for x in m.group(1).split(",") if x.strip()}
    return labels


class Scrape:
    def __init__(self, text):
        self.types = {}
        self.samples = {}
        for line in text.splitlines():
            if line.startswith("# TYPE "):
                _, _, name, typ = line.split(None, 3)
                self.types[name] = typ
            elif line and not line.startswith("#"):
                m = re.match(r"([a-zA-Z_:][a-zA-Z0-9_:]*)(\{([^}]*)\})?", line)
                labels = set(re.findall(r'([a-zA-Z_][a-zA-Z0-9_]*)="', m.group(3) or ""))
                self.samples.setdefault(m.group(1), set()).update(labels)
        self.series = set(self.samples)

    def has(self, name):
        return name in self.series

    def labels(self, name):
        return self.samples.get(name, set())


def check_queries(where, exprs, scrape, target_labels):
    """exprs: [(label, expr, legend)]; every metric must be in the scrape (histograms as _bucket,
    _sum, _count), every by()/legend label on one of its metrics or a target label."""
    used = set()
    for label, expr, legend in exprs:
        names = metric_names(expr)
        if not names:
            fail(f"{where}: {label}: query selects no metric: {expr}")
            continue
        missing = sorted(n for n in names if not scrape.has(n) and n not in {"up"})
        if missing:
            fail(f"{where}: {label}: {', '.join(missing)} not in the live /metrics scrape "
                 f"(query: {expr})")
            continue
        have = set(target_labels)
        for n in names:
            have |= scrape.labels(n)
        wanted = grouping_labels(expr) | set(re.findall(r"\{\{\s*([a-zA-Z_]\w*)\s*\}\}", legend or ""))
        wanted -= {"le"} if any(n.endswith("_bucket") for n in names) else set()
        lost = sorted(wanted - have)
        if lost:
            fail(f"{where}: {label}: labels {lost} are not on {sorted(names)} in the scrape")
        used |= names
    ok(f"{where}: {len(exprs)} queries; every metric they use is in the live scrape: {', '.join(sorted(used))}")
    return used


def check_prometheus(scrape):
    section("Prometheus (deploy/prometheus)")
    promtool = shutil.which("promtool")
    if not promtool:
        fail("promtool not found: run scripts/install-test-deps (Debian package `prometheus`)")
    else:
        r = run([promtool, "check", "config", "deploy/prometheus/prometheus.yml"])
        check(r.returncode == 0, "promtool check config deploy/prometheus/prometheus.yml (and its rule files)",
              "promtool check config deploy/prometheus/prometheus.yml failed:\n" + (r.stdout + r.stderr).rstrip())
    with open(os.path.join(DEPLOY, "prometheus/alerts.yml"), encoding="utf-8") as f:
        rules = yaml.safe_load(f)
    exprs = [(f"alert {r['alert']}", r["expr"], "") for g in rules["groups"] for r in g["rules"]]
    check_queries("deploy/prometheus/alerts.yml", exprs, scrape, {"instance", "job", "cell"})
    with open(os.path.join(DEPLOY, "prometheus/prometheus.yml"), encoding="utf-8") as f:
        prom = yaml.safe_load(f)
    return prom


def check_grafana(scrape):
    section("Grafana (deploy/grafana)")
    path = os.path.join(DEPLOY, "grafana/agdrp.json")
    try:
        with open(path, encoding="utf-8") as f:
            dash = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        fail(f"deploy/grafana/agdrp.json does not parse: {e}")
        return
    ok(f"deploy/grafana/agdrp.json parses: dashboard uid {dash.get('uid')}, {len(dash.get('panels', []))} panels")
    exprs = []
    titles = []

    def walk(panels):
        for p in panels:
            if p.get("type") == "row":
                walk(p.get("panels", []))
                continue
            titles.append(p.get("title", ""))
            targets = p.get("targets", [])
            if not targets:
                fail(f"grafana panel {p.get('title')!r} has no query")
            for t in targets:
                exprs.append((f"panel {p.get('title')!r} {t.get('refId')}", t.get("expr", ""), t.get("legendFormat", "")))
    walk(dash.get("panels", []))
    for v in dash.get("templating", {}).get("list", []):
        if v.get("type") == "query":
            q = v["query"]["query"] if isinstance(v.get("query"), dict) else v.get("query", "")
            m = re.match(r"\s*label_values\((.*),\s*([a-zA-Z_]\w*)\s*\)\s*$", q)
            if not m:
                fail(f"grafana variable ${v['name']}: unsupported query {q!r}")
                continue
            exprs.append((f"variable ${v['name']}", m.group(1), "{{" + m.group(2) + "}}"))
    check_queries("deploy/grafana/agdrp.json", exprs, scrape, {"instance", "job", "cell"})
    needed = {
        "AoI vs bound": ["agdrp_mean_aoi_slots", "agdrp_aoi_bound_slots"],
        "next-hop latency quantiles": ["histogram_quantile", "agdrp_next_hop_duration_seconds_bucket"],
        "reports accepted/refused": ["agdrp_reports_accepted_total", "agdrp_reports_refused_total"],
        "RB utilisation": ["agdrp_rb_utilisation_ratio"],
        "slot overruns": ["agdrp_slot_overruns_total"],
        "per-road congestion": ["agdrp_road_estimated_flow", "agdrp_road_estimated_travel_time_seconds"],
        "handovers by outcome": ["agdrp_handovers_total", "outcome"],
        "handover latency": ["agdrp_handover_seconds_bucket"],
        "estimate lag per neighbour": ["agdrp_cluster_estimate_lag_seconds"],
        "NATS connection state": ["agdrp_cluster_nats_connected"],
    }
    text = "\n".join(e for _, e, _ in exprs)
    for what, words in needed.items():
        check(all(w in text for w in words), f"dashboard shows {what}",
              f"dashboard lacks {what} (needs {words} in a query)")
    ds = yaml.safe_load(open(os.path.join(DEPLOY, "grafana/provisioning/datasources/prometheus.yaml")))
    uids = {d.get("uid") for d in ds["datasources"]}
    dsvar = next((v for v in dash["templating"]["list"] if v.get("type") == "datasource"), None)
    check(dsvar is not None and dsvar.get("current", {}).get("value") in uids,
          f"dashboard's datasource variable defaults to the provisioned data source {sorted(uids)}",
          f"dashboard's datasource variable must default to a provisioned uid {sorted(uids)}")
    prov = yaml.safe_load(open(os.path.join(DEPLOY, "grafana/provisioning/dashboards/agdrp.yaml")))
    return prov["providers"][0]["options"]["path"], ds["datasources"][0]["url"]


# --------------------------------------------------------------------------------------------
# The live server


def free_port():
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_nats():
    """A throwaway JetStream nats-server on a free port (scripts/install-test-deps installs it), so
    that the scrape has the city's metrics (agdrp_cluster_*) the dashboard's City row uses."""
    binary = shutil.which("nats-server") or next(
        (p for p in ("/usr/sbin/nats-server", "/usr/bin/nats-server") if os.path.exists(p)), None)
    if binary is None:
        raise SystemExit("deploy-check: FAIL: nats-server not found: run scripts/install-test-deps")
    port = free_port()
    store = tempfile.mkdtemp(prefix="agdrp-deploy-check-nats-")
    proc = subprocess.Popen([binary, "-js", "-a", "127.0.0.1", "-p", str(port), "-sd", store],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    return proc, f"nats://127.0.0.1:{port}"


def start_server(binary, nats_url):
    env = {k: v for k, v in os.environ.items() if not k.startswith("AGDRP_") and k != "DATABASE_URL"}
    env["AGDRP_LOG"] = "info"
    log = tempfile.NamedTemporaryFile("w+", prefix="agdrp-deploy-check-", suffix=".log", delete=False)
    # A throwaway SQLite database, so the store's metrics are in the scrape too; cell 0 of a
    # two-cell city, so are the city's.
    db = os.path.join(tempfile.mkdtemp(prefix="agdrp-deploy-check-db-"), "agdrp.db")
    proc = subprocess.Popen([binary, "serve", "--scenario", "tiny", "--grpc", "127.0.0.1:0", "--http", "127.0.0.1:0",
                             "--database", f"sqlite://{db}", "--nats", nats_url, "--cells", "1x2", "--cell", "0"],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    deadline = time.time() + 60
    http = None
    while time.time() < deadline and http is None:
        if proc.poll() is not None:
            break
        time.sleep(0.1)
        with open(log.name, encoding="utf-8", errors="replace") as f:
            m = re.search(r"http=(\d+\.\d+\.\d+\.\d+:\d+)", f.read())
        http = m.group(1) if m else None
    return proc, http, log.name


def http_get(addr, path):
    try:
        with urllib.request.urlopen(f"http://{addr}{path}", timeout=5) as r:
            return r.status, r.read().decode("utf-8", "replace")
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode("utf-8", "replace")
    except OSError as e:
        return None, str(e)


def live_scrape(binary):
    section(f"live server ({rel(binary)} serve --scenario tiny, cell 0 of 1x2 on a local nats-server)")
    nats, nats_url = start_nats()
    proc, http, logname = start_server(binary, nats_url)
    try:
        if http is None:
            with open(logname, encoding="utf-8", errors="replace") as f:
                tail = f.read()[-2000:]
            raise SystemExit(f"deploy-check: FAIL: the server did not log its HTTP address within 60 s "
                             f"(exit {proc.poll()}); its stderr:\n{tail}")
        ok(f"server up, HTTP on {http}")
        status = None
        for _ in range(100):
            status, _ = http_get(http, "/readyz")
            if status == 200:
                break
            time.sleep(0.1)
        check(status == 200, "/readyz answers 200 once the first slot ran",
              f"/readyz answered {status} for 10 s")
        env = dict(os.environ, AGDRP_HTTP=http)
        r = subprocess.run([os.path.join(DEPLOY, "healthcheck"), "/readyz"], env=env, capture_output=True, text=True,
                           timeout=15)
        check(r.returncode == 0, "deploy/healthcheck (the image's HEALTHCHECK) passes against the live server",
              f"deploy/healthcheck failed against the live server: {r.stderr.strip()}")
        r = subprocess.run([os.path.join(DEPLOY, "healthcheck"), "/no-such-path"], env=env, capture_output=True,
                           text=True, timeout=15)
        check(r.returncode != 0, "deploy/healthcheck fails on a non-200 answer",
              "deploy/healthcheck exited 0 on a 404")
        status, body = http_get(http, "/metrics")
        if not check(status == 200 and "agdrp_" in body, f"/metrics scraped ({len(body)} bytes)",
                     f"/metrics answered {status}"):
            raise SystemExit("deploy-check: FAIL: no /metrics scrape; cannot check the dashboard")
        scrape = Scrape(body)
    finally:
        t0 = time.time()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            rc = proc.wait()
        took = time.time() - t0
        nats.terminate()
        try:
            nats.wait(timeout=10)
        except subprocess.TimeoutExpired:
            nats.kill()
    check(rc == 0, f"SIGTERM: the server drained and exited 0 in {took:.2f} s",
          f"SIGTERM: the server exited {rc} after {took:.2f} s (log: {logname})")
    if rc == 0:
        os.unlink(logname)
    return scrape


# --------------------------------------------------------------------------------------------
# Dockerfile and compose


def dockerfile_instructions(path):
    lines, cur = [], ""
    with open(path, encoding="utf-8") as f:
        for raw in f:
            line = raw.rstrip("\n")
            if not cur and (not line.strip() or line.lstrip().startswith("#")):
                continue
            if line.lstrip().startswith("#"):
                continue
            if line.endswith("\\"):
                cur += line[:-1] + " "
                continue
            cur += line
            lines.append(cur.strip())
            cur = ""
    out = []
    for line in lines:
        op, _, rest = line.partition(" ")
        out.append((op.upper(), rest.strip()))
    return out


def dockerignore_patterns():
    p = os.path.join(ROOT, ".dockerignore")
    if not os.path.exists(p):
        return []
    with open(p, encoding="utf-8") as f:
        return [ln.strip() for ln in f if ln.strip() and not ln.startswith("#")]


def ignored(path, patterns):
    import fnmatch
    parts = path.strip("/").split("/")
    for pat in patterns:
        pat = pat.strip("/")
        for i in range(1, len(parts) + 1):
            if fnmatch.fnmatch("/".join(parts[:i]), pat) or fnmatch.fnmatch("/".join(parts[:i]), "**/" + pat) \
                    or (pat.startswith("**/") and fnmatch.fnmatch(parts[i - 1], pat[3:])):
                return True
    return False


def check_dockerfile(cli, binary):
    section("Dockerfile (deploy/Dockerfile)")
    ins = dockerfile_instructions(os.path.join(DEPLOY, "Dockerfile"))
    patterns = dockerignore_patterns()
    stages = [rest for op, rest in ins if op == "FROM"]
    check(len(stages) >= 3, f"multi-stage: {len(stages)} stages", "the Dockerfile must be multi-stage")
    text = "\n".join(f"{op} {rest}" for op, rest in ins)
    check("cargo chef cook" in text and "cargo chef prepare" in text, "dependency layer cached with cargo-chef",
          "no `cargo chef prepare/cook`: dependencies are not cached in their own layer")
    check(re.search(r"RUN .*scripts/bootstrap", text) is not None and "COPY scripts/bootstrap" in text,
          "the builder runs scripts/bootstrap (the bare-metal libtorch pin)",
          "the builder must COPY and RUN scripts/bootstrap so the image and bare metal cannot drift")
    check("deploy/collect-libs" in text, "the builder stages libraries with deploy/collect-libs",
          "the builder must stage libtorch with deploy/collect-libs")
    final = text.split("\nFROM ")[-1]
    check(final.split()[0].startswith("${RUNTIME_IMAGE}") and "ARG RUNTIME_IMAGE=debian:bookworm-slim" in text,
          "runtime stage is debian:bookworm-slim", "the runtime stage must be debian:bookworm-slim")
    check("python" not in final.lower().replace("no python", ""), "no Python in the runtime stage",
          "the runtime stage mentions python")
    for op, rest in ins:
        if op != "COPY" or "--from=" in rest:
            continue
        args = [a for a in rest.split() if not a.startswith("--")]
        for src in args[:-1]:
            full = os.path.join(ROOT, src)
            if src == ".":
                continue
            check(os.path.exists(full) and not ignored(src, patterns),
                  f"COPY {src}: exists and is in the build context",
                  f"COPY {src}: {'missing' if not os.path.exists(full) else 'excluded by .dockerignore'}")
    check(ignored("target", patterns) and ignored(".cargo/config.toml", patterns) and ignored(".git", patterns),
          ".dockerignore keeps target/, .git and the host's .cargo/config.toml out of the context",
          ".dockerignore must exclude target, .git and .cargo/config.toml")
    users = [rest for op, rest in ins if op == "USER"]
    uid = None
    if users and re.match(r"^\d+(:\d+)?$", users[-1]):
        uid = int(users[-1].split(":")[0])
    check(uid not in (None, 0), f"runs as uid {uid} (numeric, non-root)", f"USER must be a numeric non-root uid, got {users}")
    last_from = max(i for i, (op, _) in enumerate(ins) if op == "FROM")
    envs = dict(kv for op, rest in ins[last_from:] if op == "ENV"
                for kv in re.findall(r"(AGDRP_[A-Z0-9_]+)=(\S+)", rest))
    check_env_names("Dockerfile ENV", set(envs), cli)
    expose = {int(p.split("/")[0]) for op, rest in ins if op == "EXPOSE" for p in rest.split()}
    ports = {int(envs.get(v, ":0").rsplit(":", 1)[1]) for v in ("AGDRP_GRPC", "AGDRP_HTTP")}
    check(expose == ports and all(envs.get(v, "").startswith("0.0.0.0:") for v in ("AGDRP_GRPC", "AGDRP_HTTP")),
          f"EXPOSE {sorted(expose)} = the AGDRP_GRPC/AGDRP_HTTP ports, bound on 0.0.0.0",
          f"EXPOSE {sorted(expose)} must equal the ports of AGDRP_GRPC/AGDRP_HTTP ({envs}) and bind 0.0.0.0")
    check(any(op == "HEALTHCHECK" and "agdrp-healthcheck" in rest for op, rest in ins), "HEALTHCHECK agdrp-healthcheck",
          "no HEALTHCHECK running agdrp-healthcheck")
    ep = [rest for op, rest in ins if op == "ENTRYPOINT"]
    check(ep and json.loads(ep[-1]) == ["agdrp", "serve"], 'ENTRYPOINT ["agdrp", "serve"]',
          f'ENTRYPOINT must be ["agdrp", "serve"], got {ep}')
    check("LD_LIBRARY_PATH=/opt/agdrp/lib" in final and "/stage/opt/agdrp/lib" in text,
          "libraries staged to /opt/agdrp/lib, which LD_LIBRARY_PATH names",
          "the runtime must set LD_LIBRARY_PATH=/opt/agdrp/lib where collect-libs stages the libraries")
    # Exercise the staging step on the local binary, as the builder does on its release binary.
    tmp = tempfile.mkdtemp(prefix="agdrp-deploy-check-libs-")
    try:
        r = run([os.path.join(DEPLOY, "collect-libs"), binary, tmp, "--symlink", "--list"], timeout=120)
        if not check(r.returncode == 0, f"deploy/collect-libs staged: {' '.join(os.path.basename(x) for x in r.stdout.split())}",
                     f"deploy/collect-libs failed on {rel(binary)}: {r.stderr.strip()}"):
            return uid
        staged = {os.path.basename(x) for x in r.stdout.split()}
        need = {"libtorch_cpu.so", "libc10.so", "libgomp.so.1"}
        check(need <= staged, f"staged set has {sorted(need)}", f"staged set lacks {sorted(need - staged)}")
        env = dict(os.environ, LD_LIBRARY_PATH=tmp)
        r = subprocess.run(["ldd", binary], env=env, capture_output=True, text=True)
        outside = [ln.strip() for ln in r.stdout.splitlines() if "=>" in ln
                   and not re.search(r"=> (/lib|/lib64|/usr/lib|/usr/lib64|" + re.escape(tmp) + r")/", ln)]
        check(r.returncode == 0 and not outside and "not found" not in r.stdout,
              "with LD_LIBRARY_PATH at the staged dir, every non-system library resolves there (as in the image)",
              f"with LD_LIBRARY_PATH={tmp} these libraries resolve elsewhere or not at all: {outside}")
        r = subprocess.run([binary, "list"], env=env, capture_output=True, text=True, timeout=60)
        check(r.returncode == 0, "`agdrp list` runs on the staged libraries (the image's build-time smoke test)",
              f"`agdrp list` failed on the staged libraries: {r.stderr.strip()}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return uid


def check_compose(cli, prom, grafana_paths):
    section("compose (deploy/compose.yaml)")
    path = os.path.join(DEPLOY, "compose.yaml")
    with open(path, encoding="utf-8") as f:
        comp = yaml.safe_load(f)
    services = comp.get("services", {})
    for want in ("agdrp", "postgres", "prometheus", "grafana", "migrate", "loadgen"):
        check(want in services, f"service {want}", f"compose has no service {want}")
    for name, s in services.items():
        for dep in (s.get("depends_on") or {}):
            check(dep in services, f"{name} depends on {dep}", f"{name} depends on unknown service {dep}")
        b = s.get("build")
        if b:
            ctx = os.path.normpath(os.path.join(DEPLOY, b["context"]))
            check(ctx == ROOT and os.path.isfile(os.path.join(ctx, b["dockerfile"])),
                  f"{name}: builds {b['dockerfile']} with the repository root as context",
                  f"{name}: build context {ctx} / dockerfile {b['dockerfile']} must be the repo root / deploy/Dockerfile")
        for v in s.get("volumes", []) or []:
            src = v.split(":")[0]
            if src.startswith("."):
                check(os.path.exists(os.path.join(DEPLOY, src)), f"{name}: mounts {src}",
                      f"{name}: bind mount {src} does not exist (relative to deploy/)")
        env = s.get("environment") or {}
        names = set(env if isinstance(env, dict) else [e.split("=")[0] for e in env])
        if "image" in s and "agdrp" in str(s["image"]):
            if name == "agdrp":
                check_env_names(f"compose service {name}", names, cli)
            if s.get("entrypoint"):
                check_subcommand(f"compose service {name}", list(s["entrypoint"]) + [str(x) for x in s.get("command", [])], cli)
    a = services.get("agdrp", {})
    env = a.get("environment", {})
    http_port = env.get("AGDRP_HTTP", "").rsplit(":", 1)[-1]
    grpc_port = env.get("AGDRP_GRPC", "").rsplit(":", 1)[-1]
    check(env.get("AGDRP_HTTP", "").startswith("0.0.0.0:") and env.get("AGDRP_GRPC", "").startswith("0.0.0.0:"),
          "agdrp listens on 0.0.0.0 in its container", "compose agdrp must set AGDRP_GRPC/AGDRP_HTTP to 0.0.0.0:PORT")
    targets = [t for sc in prom["scrape_configs"] if sc["job_name"] == "agdrp" for c in sc["static_configs"]
               for t in c["targets"]]
    check(targets == [f"agdrp:{http_port}"], f"Prometheus scrapes agdrp:{http_port} (the HTTP port)",
          f"prometheus.yml targets {targets} must be agdrp:{http_port}")
    lg = services.get("loadgen", {})
    cmd = [str(x) for x in lg.get("command", [])]
    if "--target" in cmd:
        tgt = cmd[cmd.index("--target") + 1]
        check(tgt.endswith(f"agdrp:{grpc_port}"), f"loadgen targets the gRPC port ({tgt})",
              f"loadgen --target {tgt} must name agdrp:{grpc_port}")
    check("loadgen" in (lg.get("profiles") or []), "loadgen is optional (profile loadgen)",
          "loadgen must sit behind a profile so `up` does not start it")
    grace = float(env.get("AGDRP_SHUTDOWN_GRACE_S", "5"))
    sgp = a.get("stop_grace_period", "10s")
    sgp_s = float(sgp.rstrip("s"))
    check(sgp_s >= 2 * grace + 5, f"stop_grace_period {sgp} ≥ 2×{grace:g} s drain + 5 s flush",
          f"stop_grace_period {sgp} < 2×AGDRP_SHUTDOWN_GRACE_S + 5 s: docker would SIGKILL mid-drain")
    dash_dir, ds_url = grafana_paths
    g = services.get("grafana", {})
    check(any(v.split(":")[1].startswith(dash_dir) for v in g.get("volumes", []) if v.startswith("./grafana/agdrp.json")),
          f"grafana mounts agdrp.json under the provisioned path {dash_dir}",
          f"grafana must mount ./grafana/agdrp.json under {dash_dir}")
    check(ds_url == "http://prometheus:9090" and "prometheus" in services,
          "the Grafana data source points at the prometheus service", f"data source URL {ds_url} is not the prometheus service")
    pg = services.get("postgres", {})
    check(any(not v.startswith(".") for v in pg.get("volumes", [])) and pg.get("healthcheck"),
          "postgres keeps its data in a named volume and has a healthcheck",
          "postgres needs a named volume and a healthcheck")
    docker = shutil.which("docker")
    if docker and run([docker, "compose", "version"]).returncode == 0:
        r = run([docker, "compose", "-f", "deploy/compose.yaml", "config", "-q"])
        check(r.returncode == 0, "docker compose config -q", f"docker compose config failed: {r.stderr.strip()}")
    else:
        ok("docker compose plugin absent: compose checked structurally only (operator: docker compose config -q)")


def check_city_compose(cli):
    """deploy/compose.city.yaml: NATS with JetStream, cells 0..n-1 of one plan on one NATS and
    one database, each advertising its own service name."""
    section("compose (deploy/compose.city.yaml)")
    with open(os.path.join(DEPLOY, "compose.city.yaml"), encoding="utf-8") as f:
        comp = yaml.safe_load(f)
    services = comp.get("services", {})
    for name, s in services.items():
        for dep in (s.get("depends_on") or {}):
            check(dep in services, f"{name} depends on {dep}", f"{name} depends on unknown service {dep}")
        if s.get("entrypoint"):
            check_subcommand(f"city service {name}", list(s["entrypoint"]), cli)
    nats = services.get("nats", {})
    check("-js" in [str(a) for a in nats.get("command", [])] and nats.get("volumes"),
          "nats runs JetStream on a volume", "compose.city nats must run with -js and a data volume")
    cells = {n: s for n, s in services.items() if n.startswith("cell-")}
    ids, plans, urls, dbs = [], set(), set(), set()
    for name, s in sorted(cells.items()):
        env = s.get("environment") or {}
        check_env_names(f"city service {name}", set(env), cli)
        ids.append(int(env.get("AGDRP_CELL", -1)))
        plans.add(env.get("AGDRP_CELLS"))
        urls.add(env.get("AGDRP_NATS"))
        dbs.add(env.get("DATABASE_URL"))
        check(env.get("AGDRP_ADVERTISE") == f"{name}:{env.get('AGDRP_GRPC', '').rsplit(':', 1)[-1]}"
              and env.get("AGDRP_GRPC", "").startswith("0.0.0.0:"),
              f"{name} listens on 0.0.0.0 and advertises {env.get('AGDRP_ADVERTISE')}",
              f"{name} must listen on 0.0.0.0 and advertise its own service name and gRPC port")
        check("migrate" in (s.get("depends_on") or {}) and "nats" in (s.get("depends_on") or {}),
              f"{name} waits for migrate and nats", f"{name} must depend on migrate and nats")
    plan = next(iter(plans)) if len(plans) == 1 else None
    m = re.fullmatch(r"(\d+)[xX](\d+)", plan or "")
    n = int(m.group(1)) * int(m.group(2)) if m else None
    check(sorted(ids) == list(range(len(ids))) and (n is None or n == len(ids)),
          f"cells {sorted(ids)} are the plan {plan}'s cells, each once",
          f"cell ids {sorted(ids)} must be 0..n-1 of one plan ({plans})")
    check(len(urls) == 1 and next(iter(urls), "").startswith("nats://nats:") and len(dbs) == 1,
          "every cell joins the one NATS and shares the one database",
          f"cells must share one AGDRP_NATS (nats://nats:…) and one DATABASE_URL: {urls}, {len(dbs)} URLs")


# --------------------------------------------------------------------------------------------
# docs


def check_docs(cli):
    section("docs/DEPLOY.md")
    path = os.path.join(ROOT, "docs/DEPLOY.md")
    if not check(os.path.exists(path), "docs/DEPLOY.md exists", "docs/DEPLOY.md is missing"):
        return
    with open(path, encoding="utf-8") as f:
        doc = f.read()
    missing_env = sorted(e for e in cli.known_env if not re.search(rf"\b{e}\b", doc))
    missing_flags = sorted(f for f in cli.serve_flags if f"--{f}" not in doc)
    check(not missing_env and not missing_flags,
          f"docs/DEPLOY.md lists every `agdrp serve` flag ({len(cli.serve_flags)}) and env var ({len(cli.known_env)})",
          f"docs/DEPLOY.md lacks serve flags {missing_flags} / env vars {missing_env} (from `agdrp serve --help` and src/)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--yamllint", required=True)
    args = ap.parse_args()
    binary = os.path.abspath(args.bin)
    cli = Cli(binary)
    check_yamllint(args.yamllint)
    scrape = live_scrape(binary)
    uid = check_dockerfile(cli, binary)
    check_kubernetes(cli, uid)
    prom = check_prometheus(scrape)
    grafana_paths = check_grafana(scrape)
    check_compose(cli, prom, grafana_paths)
    check_city_compose(cli)
    check_docs(cli)
    print()
    if warnings:
        print(f"deploy-check: {len(warnings)} warning(s):")
        for w in warnings:
            print(f"  - {w}")
    if failures:
        print(f"deploy-check: FAILED ({len(failures)}):")
        for f in failures:
            print(f"  - {f}")
        return 1
    print("deploy-check: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
