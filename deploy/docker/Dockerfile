# syntax=docker/dockerfile:1
#
# One image for every Navi binary (build from the repository root):
#
#   docker build -f deploy/docker/Dockerfile -t navi:local .
#
# Stages: `onnxruntime` takes the ONNX Runtime library out of the onnxruntime PyPI
# wheel exactly as `bash tools/dev.sh onnxruntime` does on a developer machine (same
# script, same pinned version); `builder` compiles the workspace's binaries against
# Debian's OpenCV; the final stage is debian:bookworm-slim with only the OpenCV
# runtime libraries the binaries link, the shipped models (assets/), and a non-root
# user. Nothing is downloaded at run time. Each container picks its binary with its
# command, e.g. `navi-sim serve`, and reads its settings from NAVI_* variables.

# Every binary of the workspace ([[bin]] targets); crates/navi-cli/tests/integration/deploy_config.rs
# checks this list against the Cargo.toml files.
ARG NAVI_BINARIES="navi navi-sim navi-perception navi-localnav navi-place navi-reasoning navi-vlm-emulator navi-robot"

FROM debian:bookworm-slim AS onnxruntime
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      python3 python3-pip ca-certificates \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY tools/dev.sh tools/dev.sh
RUN bash tools/dev.sh onnxruntime \
 && mkdir -p /opt/onnxruntime \
 && cp -L .navi/onnxruntime/libonnxruntime.so.* /opt/onnxruntime/ \
 && cd /opt/onnxruntime && ln -s libonnxruntime.so.* libonnxruntime.so

FROM rust:1-bookworm AS builder
ARG NAVI_BINARIES
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libopencv-dev clang libclang-dev pkg-config \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --workspace --bins \
 && mkdir -p /out \
 && for b in $NAVI_BINARIES; do cp "target/release/$b" /out/; done

FROM debian:bookworm-slim
# OpenCV: exactly the libraries the binaries link (readelf NEEDED): core plus the
# modules of the `opencv` crate features in Cargo.toml (imgproc, video, features2d,
# calib3d, imgcodecs) and flann; apt adds what those link in turn (dnn, for video).
# ca-certificates: HTTPS to real VLM backends.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 \
      libopencv-video406 libopencv-features2d406 libopencv-calib3d406 \
      libopencv-flann406 ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=onnxruntime /opt/onnxruntime/ /opt/onnxruntime/
COPY --from=builder /out/ /usr/local/bin/
# Fail the build, not the first start, when a linked library is missing.
RUN for b in /usr/local/bin/navi*; do \
      if ldd "$b" | grep -q "not found"; then ldd "$b"; exit 1; fi; \
    done
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/navi navi \
 && mkdir -p /app/.navi \
 && chown navi:navi /app/.navi
WORKDIR /app
# The shipped models (navi-seg); perception's default model directory is
# assets/navi-seg, relative to this working directory.
COPY assets/ /app/assets/
ENV ORT_DYLIB_PATH=/opt/onnxruntime/libonnxruntime.so
USER 10001:10001
# Checks the service this container runs: `navi health` without an address asks every
# NAVI_<SERVICE>_LISTEN of the environment (gRPC health; the VLM emulator over HTTP).
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=3 CMD ["navi", "health"]
CMD ["navi", "--help"]
