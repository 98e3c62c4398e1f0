# The image the Kubernetes manifests run: the bench binary and a font for the plots.
#   docker build -f deploy/Dockerfile -t bench:latest .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin bench

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends fonts-dejavu-core && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/bench /usr/local/bin/bench
ENTRYPOINT []
