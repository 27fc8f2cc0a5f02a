#!/usr/bin/env bash
# End-to-end smoke check: the MiniWorld adapter serving, Navi's `navi run` against it.
#   PYTHON=/path/to/venv/bin/python NAVI_BIN=target/release/navi bash adapters/python/smoke.sh
# Prints navi's JSON summary (SR / OSR / NE / SPL) and leaves the report in $REPORT_DIR.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${PYTHON:-python3}"
navi="${NAVI_BIN:-$here/../../target/release/navi}"
# navi rejects NAVI_* variables it does not know: this one is the script's own.
unset NAVI_BIN
port="${PORT:-50171}"
limit="${LIMIT:-2}"
report="${REPORT_DIR:-/tmp/mw-report}"
# Navi's in-process perception needs ONNX Runtime (tools/dev.sh setup puts it here).
ort="$here/../../.navi/onnxruntime/libonnxruntime.so"
if [ -z "${ORT_DYLIB_PATH:-}" ] && [ -f "$ort" ]; then export ORT_DYLIB_PATH="$ort"; fi

"$python" -m navi_adapter.miniworld serve --listen "127.0.0.1:$port" \
  --episodes "$here/episodes/miniworld_val.json.gz" > /tmp/mw-smoke-server.log 2>&1 &
server=$!
trap 'kill "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true' EXIT
"$python" - "$port" <<'PY'
import sys, time, grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
ch = grpc.insecure_channel(f"127.0.0.1:{sys.argv[1]}")
h = health_pb2_grpc.HealthStub(ch)
for _ in range(300):
    try:
        if h.Check(health_pb2.HealthCheckRequest(service="navi.v1.Environment"), timeout=1).status == 1:
            sys.exit(0)
    except grpc.RpcError:
        time.sleep(0.2)
sys.exit("adapter did not become SERVING")
PY
"$navi" run --environment "http://127.0.0.1:$port" --split miniworld_val --limit "$limit" \
  --json --report-dir "$report" > /tmp/mw-smoke-navi.json
"$python" - <<'PY'
import json, sys
d = json.load(open("/tmp/mw-smoke-navi.json"))
s = d["summary"]
ndtw = "n/a" if s.get("ndtw") is None else f"{s['ndtw']:.3f}"
print(f"episodes {s['episodes']} errors {s['errors']} SR {s['sr']:.3f} OSR {s['osr']:.3f} "
      f"NE {s['ne']:.2f} m SPL {s['spl']:.3f} nDTW {ndtw} mean actions {s['mean_actions']}")
if s["errors"]:
    sys.exit(f"{s['errors']} episode(s) errored")
for e in d["episodes"]:
    print(f"  episode {e['episode_id']}: {e['failure'] or 'success'} NE {e['ne_m']:.2f} m, "
          f"{e['actions']} actions, path {e['path_length_m']:.2f} m, stop {e['stop_called']}")
print("report:", d["report"])
PY
