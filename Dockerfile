# linesplat: multi-stage build. The builder compiles the release binary (CLI + HTTP service);
# the runtime image holds only the binary and its shared libraries, runs `linesplat serve` as an
# unprivileged user, and keeps the database and blobs in a volume. (The GPU issue adds the Vulkan
# loader, libvulkan1, to the runtime stage; the video issue adds ffmpeg when that feature is
# enabled.) Not built in CI: there is no container engine on the build machines.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY migrations ./migrations
COPY openapi.yaml ./
COPY studio ./studio
COPY benches ./benches
COPY tests ./tests
COPY examples ./examples
RUN cargo build --release --locked --bin linesplat

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /var/lib/linesplat --create-home linesplat \
    && mkdir -p /var/lib/linesplat/data \
    && chown -R linesplat:linesplat /var/lib/linesplat
COPY --from=build /src/target/release/linesplat /usr/local/bin/linesplat
COPY examples /usr/share/linesplat/examples
USER linesplat
ENV LINESPLAT_ADDR=0.0.0.0:8080 \
    LINESPLAT_DATA_DIR=/var/lib/linesplat/data \
    RUST_LOG=info
VOLUME ["/var/lib/linesplat/data"]
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/readyz || exit 1
ENTRYPOINT ["linesplat"]
CMD ["serve"]
