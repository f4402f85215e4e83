# Developer entry points.  Every target that compiles Rust runs
# scripts/bootstrap first: it provisions the torch==2.15.0 venv that tch links
# against and writes the git-ignored .cargo/config.toml (LIBTORCH + rpath).
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := build

CARGO ?= cargo
SCENARIO ?= scenarios/paper.toml

# $(call section,Title): a visible header between the steps of a target.
section = @printf '\n==== %s ====\n' "$(1)"

.PHONY: all bootstrap test-deps build run compare test fuzz bench fmt clean deploy-check

all: build

bootstrap:
	@scripts/bootstrap

# Debian packages the tests need (promtool, PostgreSQL) and a throwaway PostgreSQL on
# 127.0.0.1:55432 for tests/store.rs, and SUMO 1.28 in a cached venv (scripts/sumo-env) for the
# SUMO tests; idempotent, quiet when already installed and running.
test-deps:
	@scripts/install-test-deps
	@scripts/sumo-env
	@scripts/install-browser-deps
	@scripts/start-postgres >/dev/null

build: bootstrap
	$(CARGO) build --release

# The server on its embedded defaults, driven by the bundled fleet (agdrp loadgen) until Ctrl-C.
run: build
	SCENARIO=$(SCENARIO) scripts/run-demo

# The offline comparison table of every analytic policy (what `make run` did before the server).
compare: build
	./target/release/agdrp simulate --compare --scenario $(SCENARIO)

test: bootstrap test-deps
	$(call section,cargo fmt --all -- --check)
	$(CARGO) fmt --all -- --check
	$(call section,cargo clippy --all-targets -- -D warnings)
	$(CARGO) clippy --all-targets -- -D warnings
	$(call section,cargo test --all-targets)
	AGDRP_TEST_POSTGRES_URL="$${AGDRP_TEST_POSTGRES_URL:-postgres://postgres@127.0.0.1:55432/postgres}" $(CARGO) test --all-targets
	$(call section,cargo test --doc)
	$(CARGO) test --doc
	$(call section,scripts/fuzz (each target $${FUZZ_SECONDS:-20} s))
	scripts/fuzz
	$(call section,scripts/deploy-check)
	scripts/deploy-check
	$(call section,make test: all checks passed)

# The fuzz targets of fuzz/ for FUZZ_SECONDS each (default 20; docs/SECURITY.md).
fuzz: bootstrap
	scripts/fuzz

# Offline validation of deploy/ (Dockerfile, compose, Prometheus, Grafana, Kubernetes); docs/DEPLOY.md.
deploy-check: bootstrap test-deps
	scripts/deploy-check

bench: bootstrap
	$(CARGO) bench --bench sim_step --bench decide

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
