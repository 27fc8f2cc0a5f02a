# The dev Postgres of postgres.yaml (a throwaway password for a throwaway database).
apiVersion: v1
kind: Secret
metadata:
  name: navi-database
stringData:
  url: "postgres://navi:navi-dev@postgres:5432/navi?sslmode=disable"
