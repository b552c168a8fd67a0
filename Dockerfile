# linesplat's container image: `linesplat serve` on port 8080, as an unprivileged user, with its
# database and blobs in a volume. docs/service.md ("Container image") has the ports, volume,
# environment and health check; compose.yaml runs one node, or two on PostgreSQL.
#
#   docker build -t linesplat .                        (or: podman build --format docker ...)
#   docker build --build-arg FEATURES=s3 -t linesplat:s3 .
#
# Stages: `sources` (what the build reads), `build` (the release binary from source, its
# dependencies in a layer of their own), `runtime` (everything of the image but the binary), and
# the last stage, the image: the runtime with the binary. `prebuilt` is CI's variant of the last
# stage with a binary built outside (see .ci/container.sh).
# What the build reads, and nothing else: the manifests, the sources and the files they embed
# (shaders, the studio page, the API spec, the migrations). The benches are named in Cargo.toml,
# so cargo wants them too. CI exports this stage and compiles it (.ci/container.sh).
FROM scratch AS sources
COPY Cargo.toml Cargo.lock /src/
COPY .cargo /src/.cargo
COPY src /src/src
COPY shaders /src/shaders
COPY studio /src/studio
COPY migrations /src/migrations
COPY openapi.yaml /src/
COPY benches /src/benches

FROM docker.io/library/rust:1-bookworm AS build
# Cargo features on top of the default ones (cli, service, onnx, gpu), e.g. `s3` or
# `webhooks-https`; comma or space separated.
ARG FEATURES=""
WORKDIR /src
# No debug info (the image is for running, and it makes the binary six times larger); symbol
# names stay, so backtraces still name functions.
ENV CARGO_PROFILE_RELEASE_DEBUG=0 \
    CARGO_PROFILE_RELEASE_STRIP=debuginfo
COPY --from=sources /src/Cargo.toml /src/Cargo.lock ./
COPY --from=sources /src/.cargo ./.cargo
# Every dependency, built against empty stand-ins for the crate's own targets: this layer is
# rebuilt only when Cargo.toml, Cargo.lock or FEATURES change.
RUN mkdir -p src benches \
    && echo 'fn main() {}' > src/main.rs \
    && touch src/lib.rs \
    && echo 'fn main() {}' > benches/render.rs \
    && cp benches/render.rs benches/gpu.rs \
    && cargo build --release --locked --bin linesplat --features "$FEATURES" \
    && rm -rf src benches
COPY --from=sources /src/ ./
# The stand-ins above may be newer than the sources copied in: touch them so cargo rebuilds.
RUN touch src/main.rs src/lib.rs \
    && cargo build --release --locked --bin linesplat --features "$FEATURES" \
    && install -D target/release/linesplat /out/linesplat

FROM docker.io/library/debian:bookworm-slim AS runtime
# libvulkan1: the Vulkan loader, so the GPU backend starts where a GPU and its driver are passed
# in (the service falls back to the CPU renderer where none is). ca-certificates: TLS for the
# optional s3 and webhooks-https features.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libvulkan1 ca-certificates \
    && rm -rf /var/lib/apt/lists/* /var/cache/apt/* /var/log/* \
    && useradd --uid 10001 --user-group --shell /usr/sbin/nologin --home-dir /var/lib/linesplat --create-home linesplat \
    && mkdir -p /var/lib/linesplat/data /var/lib/linesplat/blobs \
    && chown -R linesplat:linesplat /var/lib/linesplat
COPY examples/drawing.png /usr/share/linesplat/examples/drawing.png
COPY schema /usr/share/linesplat/schema
COPY openapi.yaml /usr/share/linesplat/openapi.yaml
USER linesplat
WORKDIR /var/lib/linesplat
# The grace is shorter than the 10 s that `docker stop` and `podman stop` wait before SIGKILL,
# so a stop hands running jobs back to the queue rather than being cut off.
ENV LINESPLAT_ADDR=0.0.0.0:8080 \
    LINESPLAT_DATA_DIR=/var/lib/linesplat/data \
    LINESPLAT_SHUTDOWN_GRACE_SECONDS=8 \
    RUST_LOG=info
VOLUME ["/var/lib/linesplat/data"]
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["linesplat", "healthcheck"]
ENTRYPOINT ["linesplat"]
CMD ["serve"]

# CI's image: the runtime with a binary built outside (on a glibc no newer than bookworm's),
# given as the named build context `prebuilt-bin` (`--build-context prebuilt-bin=DIR`), so CI
# tests the image without a second release build. Not for users.
FROM runtime AS prebuilt
COPY --from=prebuilt-bin linesplat /usr/local/bin/linesplat

# The image: the runtime with the binary built from source.
FROM runtime
COPY --from=build /out/linesplat /usr/local/bin/linesplat
