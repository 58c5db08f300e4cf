# The mbhyperneat image: `master` and `worker` in a small runtime image.
#
#   docker build -f deploy/Dockerfile -t mbhyperneat .
#
# Two build arguments let the runtime stage be reused without the builder
# (deploy/test-compose.sh does this on machines that cannot pull images):
#   RUNTIME_BASE  the runtime base image (default debian:bookworm-slim)
#   BINARIES      an image holding /out/master, /out/worker and /out/data
#                 (default: the builder stage below)
ARG RUNTIME_BASE=debian:bookworm-slim
ARG BINARIES=builder

FROM rust:1-bookworm AS builder
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p master -p worker \
 && mkdir -p /out/data \
 && cp target/release/master target/release/worker /out/

FROM ${BINARIES} AS binaries

FROM ${RUNTIME_BASE} AS runtime
COPY --from=binaries /out/master /out/worker /usr/local/bin/
# The SQLite file lives in /data (a volume); owned by the unprivileged user.
COPY --from=binaries --chown=10001:10001 /out/data /data
USER 10001:10001
WORKDIR /data
EXPOSE 50051
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=3 \
  CMD ["/usr/local/bin/master", "health", "--addr", "http://127.0.0.1:50051"]
CMD ["/usr/local/bin/master", "serve", "--listen", "0.0.0.0:50051", "--db", "/data/mbh.sqlite"]
