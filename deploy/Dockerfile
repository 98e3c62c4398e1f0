# The image the Kubernetes manifests run: the bench binary, the libtorch it links (the CPU part of
# the torch wheel, installed as scripts/setup.sh installs it) at the very path its run-time search
# path names, and a font for the plots.
#   docker build -f deploy/Dockerfile -t bench:latest .
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv && rm -rf /var/lib/apt/lists/*
WORKDIR /src
# libtorch first, in a layer of its own: it changes only with scripts/setup.sh.
COPY scripts/setup.sh scripts/setup.sh
RUN bash scripts/setup.sh
COPY . .
RUN cargo build --release --locked --bin bench
# What the runtime stage keeps, at the same absolute paths: libtorch's lib/ (the binary's rpath,
# without the Python bindings) and the CUDA runtime libraries next to it that libtorch_cpu.so
# links (through its own $ORIGIN/../../nvidia/cu13/lib). The build fails here if the binary
# cannot find a library.
RUN torch="$(readlink -f .venv/libtorch)" \
    && mkdir -p /runtime \
    && cp -a --parents "$torch/lib" "$(readlink -f "$torch/../nvidia/cu13/lib")" /runtime \
    && rm -f "/runtime$torch/lib/libtorch_python.so" \
    && if ldd target/release/bench | grep "not found"; then exit 1; fi \
    && cp target/release/bench /runtime/bench

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends fonts-dejavu-core && rm -rf /var/lib/apt/lists/*
COPY --from=build /runtime/src /src
COPY --from=build /runtime/bench /usr/local/bin/bench
# The binary starts: every library it links is where it looks.
RUN bench --version
ENTRYPOINT []
