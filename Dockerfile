# linesplat: multi-stage build. The builder compiles the release binary; the runtime image holds
# only the binary and its shared libraries. (The GPU issue adds the Vulkan loader, libvulkan1,
# to the runtime stage; the video issue adds ffmpeg when that feature is enabled.)
FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
COPY tests ./tests
RUN cargo build --release --locked --bin linesplat

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/linesplat linesplat
COPY --from=build /src/target/release/linesplat /usr/local/bin/linesplat
COPY examples /usr/share/linesplat/examples
USER linesplat
ENTRYPOINT ["linesplat"]
CMD ["--help"]
