# TEMPLATES, no real values. Replace them before applying to a real cluster (or
# create the Secrets yourself and drop this file from the kustomization):
#
#   kubectl -n navi create secret generic navi-database \
#     --from-literal=url='postgres://USER:PASSWORD@HOST:5432/DB?sslmode=require'
#   kubectl -n navi create secret generic navi-backbones \
#     --from-literal=DASHSCOPE_API_KEY=... --from-literal=OPENAI_API_KEY=...
#
# navi-database/url is the store of the workers and the sweep Job (`--store`), and
# KEDA's connection to count queued jobs (keda.yaml). navi-backbones holds the API
# keys the reasoning service reads through NAVI_BACKBONE_<NAME>_API_KEY_ENV; the
# built-in backbones (navi-rules, the emulator) need none.
apiVersion: v1
kind: Secret
metadata:
  name: navi-database
type: Opaque
stringData:
  url: "postgres://navi:CHANGE-ME@postgres:5432/navi?sslmode=disable"
---
apiVersion: v1
kind: Secret
metadata:
  name: navi-backbones
type: Opaque
stringData:
  DASHSCOPE_API_KEY: ""
  OPENAI_API_KEY: ""
