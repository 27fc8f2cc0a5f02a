#!/usr/bin/env bash
# Regenerates the Python stubs of the navi.v1 protos into navi_adapter/_gen/.
# Needs grpcio-tools (pip install grpcio-tools). Run from anywhere.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
proto_root="$here/../../proto"
out="$here/navi_adapter/_gen"
python="${PYTHON:-python3}"
rm -rf "$out/navi"
mkdir -p "$out"
"$python" -m grpc_tools.protoc -I "$proto_root" \
  --python_out="$out" --pyi_out="$out" --grpc_python_out="$out" \
  "$proto_root"/navi/v1/common.proto \
  "$proto_root"/navi/v1/environment.proto \
  "$proto_root"/navi/v1/evaluator.proto
# The generated modules import each other as `navi.v1.*`; make them package-relative.
for f in "$out"/navi/v1/*.py "$out"/navi/v1/*.pyi; do
  sed -i -E 's/^from navi\.v1 import /from navi_adapter._gen.navi.v1 import /' "$f"
done
touch "$out/__init__.py" "$out/navi/__init__.py" "$out/navi/v1/__init__.py"
echo "stubs written to $out/navi/v1"
