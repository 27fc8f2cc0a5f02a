#!/usr/bin/env bash
# Offline validation of the deployment files; exits non-zero on any error.
#
#   bash deploy/validate.sh
#
# 1. compose.yaml: `docker compose config` when the Compose plugin is installed
#    (skipped with a message otherwise), and the compose-spec JSON schema
#    (check-jsonschema's built-in copy) always.
# 2. Kubernetes: the base and each overlay rendered with `kubectl kustomize` (or
#    `kustomize build`), plus the sweep Job template, against the Kubernetes OpenAPI
#    schemas bundled in kubernetes-validate (--strict: unknown fields are errors).
#    kubernetes-validate has no schema for KEDA's CRDs (ScaledObject,
#    TriggerAuthentication): those are checked against the models generated from
#    KEDA's CRDs in the npm package @kubernetes-models/keda, when node is present.
# 3. The Grafana dashboard is JSON.
#
# The Python and npm tools go into .navi/validate/ (from PyPI and npm, pinned).
# What the files mean for the binaries (commands, flags, NAVI_* variables, ports) is
# checked by `cargo test -p navi-cli --test integration deploy_config::`, not here.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TOOLS="$ROOT/.navi/validate"
CHECK_JSONSCHEMA_VERSION="0.39.0"
KUBERNETES_VALIDATE_VERSION="1.37.0"
KEDA_MODELS_VERSION="2.0.0"
JS_YAML_VERSION="4.1.0"

failures=0
log() { printf '[validate] %s\n' "$*" >&2; }
fail() { log "FAIL: $*"; failures=$((failures + 1)); }

python_tools() {
  local venv="$TOOLS/venv"
  if [ ! -x "$venv/bin/kubernetes-validate" ] || [ ! -x "$venv/bin/check-jsonschema" ]; then
    log "installing check-jsonschema $CHECK_JSONSCHEMA_VERSION and kubernetes-validate $KUBERNETES_VALIDATE_VERSION into $venv"
    python3 -m venv "$venv" || return 1
    "$venv/bin/python" -m pip install -q --disable-pip-version-check \
      "check-jsonschema==$CHECK_JSONSCHEMA_VERSION" \
      "kubernetes-validate==$KUBERNETES_VALIDATE_VERSION" || return 1
  fi
  PATH="$venv/bin:$PATH"
}

node_tools() {
  command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1 || return 1
  local dir="$TOOLS/node"
  if [ ! -d "$dir/node_modules/@kubernetes-models/keda" ]; then
    log "installing @kubernetes-models/keda $KEDA_MODELS_VERSION into $dir"
    mkdir -p "$dir"
    (cd "$dir" && npm install --silent --no-audit --no-fund --no-save \
      "@kubernetes-models/keda@$KEDA_MODELS_VERSION" "js-yaml@$JS_YAML_VERSION" >/dev/null) || return 1
  fi
  cat > "$dir/check-keda.mjs" <<'EOF'
// Validates every keda.sh object of the given YAML files against the models
// generated from KEDA's CRDs; exits 1 on any invalid or unknown one.
import fs from 'node:fs';
import yaml from 'js-yaml';
import * as keda from '@kubernetes-models/keda/keda.sh/v1alpha1';
let bad = 0, seen = 0;
for (const file of process.argv.slice(2)) {
  for (const doc of yaml.loadAll(fs.readFileSync(file, 'utf8'))) {
    if (!doc || !String(doc.apiVersion).startsWith('keda.sh/')) continue;
    seen++;
    const Kind = keda[doc.kind];
    const what = `${file}: ${doc.kind}/${doc.metadata?.name}`;
    if (!Kind) { console.log(`FAIL ${what}: no such KEDA kind`); bad++; continue; }
    try { new Kind(doc).validate(); console.log(`ok   ${what}`); }
    catch (e) { console.log(`FAIL ${what}: ${e.message}`); bad++; }
  }
}
if (seen === 0) { console.log('FAIL no KEDA object found'); bad++; }
process.exit(bad ? 1 : 0);
EOF
}

render() {
  if command -v kubectl >/dev/null 2>&1; then
    kubectl kustomize "$1"
  elif command -v kustomize >/dev/null 2>&1; then
    kustomize build "$1"
  else
    return 127
  fi
}

cd "$ROOT" || exit 1

# --- 1. compose ------------------------------------------------------------------
if docker compose version >/dev/null 2>&1; then
  if docker compose -f compose.yaml config -q; then
    log "ok: docker compose config"
  else
    fail "docker compose config"
  fi
  if docker compose -f compose.yaml --profile demo config -q; then
    log "ok: docker compose --profile demo config"
  else
    fail "docker compose --profile demo config"
  fi
else
  log "skipped: docker compose config (no Docker Compose plugin here); schema check only"
fi

if ! python_tools; then
  fail "could not install the Python validators"
  exit 1
fi
if check-jsonschema --builtin-schema vendor.compose-spec compose.yaml; then
  log "ok: compose.yaml against the compose-spec schema"
else
  fail "compose.yaml against the compose-spec schema"
fi

# --- 2. Kubernetes ---------------------------------------------------------------
out="$TOOLS/rendered"
rm -rf "$out" && mkdir -p "$out"
rendered=()
for k in base overlays/dev overlays/scale; do
  name="${k//\//-}"
  if render "deploy/k8s/$k" > "$out/$name.yaml" 2> "$out/$name.err"; then
    log "ok: rendered deploy/k8s/$k ($(grep -c '^kind:' "$out/$name.yaml") objects)"
    rendered+=("$out/$name.yaml")
  elif [ $? -eq 127 ]; then
    log "no kubectl or kustomize: validating the base's files one by one (overlays not rendered)"
    for f in deploy/k8s/base/*.yaml; do
      [ "$(basename "$f")" = kustomization.yaml ] && continue
      rendered+=("$f")
    done
    break
  else
    cat "$out/$name.err" >&2
    fail "kustomize deploy/k8s/$k"
  fi
done
rendered+=("deploy/k8s/jobs/sweep-job.yaml")

# kubernetes-validate warns (exit 0) on kinds it has no schema for: the KEDA CRDs.
if kubernetes-validate --strict --quiet "${rendered[@]}"; then
  log "ok: Kubernetes schemas (--strict) for ${#rendered[@]} files; KEDA kinds are checked next"
else
  fail "Kubernetes schema validation"
fi

if node_tools; then
  if node "$TOOLS/node/check-keda.mjs" "${rendered[@]}"; then
    log "ok: KEDA objects against @kubernetes-models/keda"
  else
    fail "KEDA objects"
  fi
else
  log "skipped: KEDA ScaledObject / TriggerAuthentication schemas (no node + npm here)"
fi

# --- 3. Grafana ------------------------------------------------------------------
for f in deploy/grafana/dashboards/*.json; do
  if python3 -m json.tool "$f" >/dev/null; then
    log "ok: $f is JSON"
  else
    fail "$f is not JSON"
  fi
done

if [ "$failures" -gt 0 ]; then
  log "$failures check(s) failed"
  exit 1
fi
log "all checks passed"
