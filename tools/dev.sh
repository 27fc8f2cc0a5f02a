#!/usr/bin/env bash
# Navi developer chores. Idempotent; safe to run on a fresh Debian 12 machine with Rust.
#
#   bash tools/dev.sh setup   install what is missing: apt packages, the ONNX Runtime
#                             library (from the onnxruntime PyPI wheel) into .navi/,
#                             and start Postgres and Redis when they are not running
#   bash tools/dev.sh demo    setup, then the main job (`navi demo`)
#   bash tools/dev.sh test    setup, then fmt, clippy and the whole test suite
#   bash tools/dev.sh onnxruntime   only the ONNX Runtime library into .navi/ (the
#                             container build uses this, see deploy/docker/Dockerfile)
#   bash tools/dev.sh adapters  the Python adapter kit and MiniWorld into .navi/py (a
#                             virtual environment; `test` does this too)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ORT_VERSION="1.32.0"
ORT_DIR="$ROOT/.navi/onnxruntime"
# python3-venv and the Mesa GL/EGL libraries: the Python adapter kit and MiniWorld's
# headless software rendering (adapters/python).
APT_PACKAGES=(libopencv-dev clang libclang-dev pkg-config python3-pip python3-venv curl ca-certificates
  libegl1 libgl1 libgl1-mesa-dri libglu1-mesa)

log() { printf '[navi] %s\n' "$*" >&2; }

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

apt_updated=0
apt_install() {
  if [ "$apt_updated" -eq 0 ]; then
    as_root apt-get update -qq
    apt_updated=1
  fi
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

setup_apt() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    log "installing apt packages: ${missing[*]}"
    apt_install "${missing[@]}"
  fi
}

setup_ort() {
  if [ -f "$ORT_DIR/libonnxruntime.so.$ORT_VERSION" ]; then return; fi
  log "fetching onnxruntime $ORT_VERSION from PyPI"
  local tmp
  tmp="$(mktemp -d)"
  python3 -m pip download -q --no-deps --only-binary=:all: "onnxruntime==$ORT_VERSION" -d "$tmp"
  python3 -m zipfile -e "$tmp"/onnxruntime-*.whl "$tmp/wheel"
  mkdir -p "$ORT_DIR"
  cp "$tmp/wheel/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION" "$ORT_DIR/"
  ln -sf "libonnxruntime.so.$ORT_VERSION" "$ORT_DIR/libonnxruntime.so"
  rm -rf "$tmp"
}

# The missions test validates /openapi.json with the PyPI openapi-spec-validator.
OPENAPI_VALIDATOR_VERSION="0.9.0"
setup_openapi_validator() {
  if python3 -c "import openapi_spec_validator" 2>/dev/null; then return; fi
  log "installing openapi-spec-validator $OPENAPI_VALIDATOR_VERSION from PyPI"
  python3 -m pip install -q --break-system-packages "openapi-spec-validator==$OPENAPI_VALIDATOR_VERSION" 2>/dev/null \
    || python3 -m pip install -q "openapi-spec-validator==$OPENAPI_VALIDATOR_VERSION"
}

# The adapter kit (adapters/python) with MiniWorld and pytest, in its own virtual
# environment so that nothing lands in the system Python.
PY_DIR="$ROOT/.navi/py"
setup_adapters() {
  if [ -x "$PY_DIR/bin/python" ] && "$PY_DIR/bin/python" -c "import navi_adapter, miniworld, pytest" 2>/dev/null; then
    return
  fi
  log "installing the Python adapter kit and MiniWorld into $PY_DIR"
  python3 -m venv "$PY_DIR"
  "$PY_DIR/bin/python" -m pip install -q -e "$ROOT/adapters/python[miniworld,test]"
}

# The kit's tests (against the debug builds of navi and navi-sim), then the MiniWorld
# adapter's smoke run: `navi run` on one of its episodes.
test_adapters() {
  local target="${CARGO_TARGET_DIR:-$ROOT/target}"
  NAVI_BIN="$target/debug/navi" NAVI_SIM_BIN="$target/debug/navi-sim" \
    "$PY_DIR/bin/python" -m pytest -q "$ROOT/adapters/python"
  PYTHON="$PY_DIR/bin/python" NAVI_BIN="$target/debug/navi" LIMIT=1 \
    bash "$ROOT/adapters/python/smoke.sh"
}

pg_up() { (exec 3<>/dev/tcp/127.0.0.1/5432) 2>/dev/null; }
redis_up() { (exec 3<>/dev/tcp/127.0.0.1/6379) 2>/dev/null; }

wait_for() {
  local what="$1" check="$2"
  for _ in $(seq 1 60); do
    if "$check"; then return 0; fi
    sleep 0.5
  done
  log "$what did not come up"
  return 1
}

setup_postgres() {
  if pg_up; then return; fi
  if ! command -v pg_ctlcluster >/dev/null 2>&1; then
    log "installing postgresql"
    apt_install postgresql
  fi
  local version
  version="$(ls /etc/postgresql | sort -V | tail -n 1)"
  log "starting postgresql $version"
  as_root pg_ctlcluster --skip-systemctl-redirect "$version" main start || true
  wait_for postgres pg_up
  # Tests connect as postgres/postgres over TCP; a fresh cluster needs that password.
  as_root su postgres -c "psql -q -c \"ALTER USER postgres PASSWORD 'postgres'\"" >/dev/null 2>&1 || true
}

setup_redis() {
  if redis_up; then return; fi
  if ! command -v redis-server >/dev/null 2>&1; then
    log "installing redis"
    apt_install redis-server
  fi
  log "starting redis"
  as_root mkdir -p /var/lib/redis /var/log/redis
  as_root redis-server --daemonize yes --bind 127.0.0.1 --port 6379 --save "" --appendonly no \
    --dir /var/lib/redis --logfile /var/log/redis/navi.log
  wait_for redis redis_up
}

setup() {
  setup_apt
  setup_ort
  setup_openapi_validator
  setup_postgres
  setup_redis
  setup_adapters
  export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$ORT_DIR/libonnxruntime.so}"
}

# Runs a named phase and records how long it took (printed at the end of `test`).
PHASES=()
T0=$SECONDS
phase() {
  local name="$1" t=$SECONDS
  shift
  "$@"
  PHASES+=("$name $((SECONDS - t)) s")
  log "phase $name: $((SECONDS - t)) s"
}

cmd="${1:-help}"
case "$cmd" in
  setup)
    setup
    ;;
  onnxruntime)
    setup_ort
    ;;
  adapters)
    setup_apt
    setup_adapters
    ;;
  demo)
    setup
    cd "$ROOT"
    cargo run --release -q -p navi-cli --bin navi -- demo
    ;;
  test)
    phase setup setup
    cd "$ROOT"
    export NAVI_TEST_DATABASE_URL="${NAVI_TEST_DATABASE_URL:-postgres://postgres:postgres@127.0.0.1:5432/postgres}"
    export NAVI_TEST_REDIS_URL="${NAVI_TEST_REDIS_URL:-redis://127.0.0.1:6379}"
    phase fmt cargo fmt --all -- --check
    if command -v clippy-driver >/dev/null 2>&1; then
      # Clippy rides on the test build: clippy-driver wraps rustc for the workspace's
      # own crates (what `cargo clippy` does over a check build), so the dependencies
      # are compiled once, not in check mode and then again for the tests (that was
      # 6 of CI's 19 minutes). -D warnings stops at the workspace: cargo caps lints for
      # registry dependencies. The tests phase keeps both, or it would rebuild.
      export RUSTC_WORKSPACE_WRAPPER="$(command -v clippy-driver)"
      export RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-D warnings"
      phase clippy+build cargo test --workspace --no-run -q
    else
      phase clippy cargo clippy --workspace --all-targets -q -- -D warnings
      phase build cargo test --workspace --no-run -q
    fi
    phase tests cargo test --workspace
    phase adapters test_adapters
    log "phases: ${PHASES[*]} (total $((SECONDS - T0)) s)"
    ;;
  *)
    sed -n '2,14p' "$0"
    ;;
esac
