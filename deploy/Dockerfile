# syntax=docker/dockerfile:1.7
#
# agdrp base-station server image.  Build from the repository root (the context must be the root):
#
#   docker build -f deploy/Dockerfile -t agdrp:0.1.0 .
#
# Stages:
#   chef     Rust toolchain + python3-venv + cargo-chef
#   planner  `cargo chef prepare`: the dependency recipe (changes only when Cargo.toml/lock do)
#   builder  scripts/bootstrap installs the pinned torch==2.15.0 wheel (the very script and pin a
#            bare-metal build uses), `cargo chef cook` builds the dependencies (cached layer),
#            then the crate; deploy/collect-libs stages the libtorch .so files the binary needs
#   runtime  debian:bookworm-slim, no Python, no compiler: the binary, those libraries, the
#            shipped policies/ and scenarios/, a non-root user, `agdrp serve` as entrypoint
#
# Libraries: the binary's RUNPATH points at the builder's venv, which does not exist at run time;
# the runtime stage puts the libraries in /opt/agdrp/lib and sets LD_LIBRARY_PATH to it (searched
# before RUNPATH), and the build fails if `ldd` finds anything missing.
#
# CPU image (default): built with AGDRP_NO_CUDA_LINK=1, so the binary does not link libtorch_cuda;
# only libtorch_cpu/libc10/libgomp (+ the wheel's small libcudart/libcupti, which libtorch_cpu of
# the CUDA wheel needs) are copied: ~0.5 GB of libraries.
# CUDA image: --build-arg AGDRP_CUDA=1 links libtorch_cuda and copies the wheel's whole torch/lib
# and nvidia/*/lib (~4 GB); run it with the NVIDIA container toolkit (`--gpus all`).
# A smaller builder: --build-arg PIP_INDEX_URL=https://download.pytorch.org/whl/cpu installs the
# CPU-only wheel of the same version (bootstrap accepts 2.15.0+cpu); the default is PyPI, exactly
# what scripts/bootstrap installs on bare metal.

ARG RUST_IMAGE=rust:1.95-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS chef
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/*
RUN cargo install cargo-chef --locked --version '~0.1'
WORKDIR /src

FROM chef AS planner
COPY . .
RUN cargo chef prepare --recipe-path recipe.json

FROM chef AS builder
ARG AGDRP_CUDA=0
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
# The torch venv lives under /opt/agdrp-cache (bootstrap's AGDRP_CACHE), not in the checkout.
ENV AGDRP_CACHE=/opt/agdrp-cache \
    CARGO_TERM_COLOR=never \
    PIP_NO_INPUT=1 \
    PIP_PROGRESS_BAR=off
# 1. libtorch, from the same script and pin as bare metal (writes /src/.cargo/config.toml).
COPY scripts/bootstrap scripts/bootstrap
RUN --mount=type=cache,target=/root/.cache/pip scripts/bootstrap
# 2. Dependencies only: rebuilt when Cargo.toml/Cargo.lock change, not on a source change.
COPY --from=planner /src/recipe.json recipe.json
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    if [ "$AGDRP_CUDA" != 1 ]; then export AGDRP_NO_CUDA_LINK=1; fi \
 && cargo chef cook --release --locked --recipe-path recipe.json
# 3. The crate itself.
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    if [ "$AGDRP_CUDA" != 1 ]; then export AGDRP_NO_CUDA_LINK=1; fi \
 && scripts/bootstrap >/dev/null \
 && cargo build --release --locked --bin agdrp \
 && strip --strip-debug target/release/agdrp \
 && install -D -m 0755 target/release/agdrp /stage/usr/local/bin/agdrp \
 && if [ "$AGDRP_CUDA" = 1 ]; then all=--all-torch; else all=; fi \
 && deploy/collect-libs target/release/agdrp /stage/opt/agdrp/lib $all

FROM ${RUNTIME_IMAGE} AS runtime
ARG AGDRP_CUDA=0
LABEL org.opencontainers.image.title="agdrp" \
      org.opencontainers.image.description="AoI-guaranteed dynamic route planning: base-station server (agdrp serve)" \
      org.opencontainers.image.licenses="MIT"
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libstdc++6 \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 agdrp \
 && useradd --system --uid 10001 --gid agdrp --home-dir /var/lib/agdrp --create-home \
      --shell /usr/sbin/nologin agdrp
COPY --from=builder /stage/ /
COPY policies/ /opt/agdrp/policies/
COPY scenarios/ /opt/agdrp/scenarios/
COPY deploy/healthcheck /usr/local/bin/agdrp-healthcheck
# Containers listen on every interface; the ports are the server's defaults.
ENV LD_LIBRARY_PATH=/opt/agdrp/lib \
    AGDRP_GRPC=0.0.0.0:50051 \
    AGDRP_HTTP=0.0.0.0:8080 \
    AGDRP_SCENARIO=/opt/agdrp/scenarios/paper.toml \
    AGDRP_POLICY=/opt/agdrp/policies/sac-agdrp-per-vehicle-paper.safetensors
LABEL io.agdrp.cuda="${AGDRP_CUDA}"
# Fail the build, not the first start, if a library is missing.
RUN if ldd /usr/local/bin/agdrp | grep 'not found'; then \
      echo "runtime image: agdrp misses the libraries above" >&2; exit 1; fi \
 && agdrp list >/dev/null \
 && agdrp serve --help >/dev/null
USER 10001:10001
WORKDIR /var/lib/agdrp
EXPOSE 50051/tcp 8080/tcp
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 CMD ["agdrp-healthcheck", "/readyz"]
ENTRYPOINT ["agdrp", "serve"]
