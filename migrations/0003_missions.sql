-- Fleet missions: tenants, their operator API keys, robots (with their own
-- credentials), missions with their event log and anchor graph, and an audit log of
-- mission commands. Every row below tenants belongs to exactly one tenant; every
-- query of the missions service filters on it, so another tenant's rows are absent
-- rather than forbidden. Postgres only (the embedded SQLite store has no missions).

CREATE TABLE tenants (
    id         UUID PRIMARY KEY,
    name       TEXT NOT NULL UNIQUE CHECK (length(name) BETWEEN 1 AND 128),
    created_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- Operator keys: `navi_<key_id>_<secret>`; only an argon2 PHC hash of the secret is kept.
CREATE TABLE api_keys (
    key_id      TEXT PRIMARY KEY CHECK (length(key_id) BETWEEN 8 AND 32),
    tenant_id   UUID NOT NULL REFERENCES tenants (id) ON DELETE CASCADE,
    secret_hash TEXT NOT NULL,
    scopes      TEXT[] NOT NULL,
    label       TEXT NOT NULL DEFAULT '' CHECK (length(label) <= 256),
    created_at  TIMESTAMPTZ NOT NULL DEFAULT now(),
    revoked_at  TIMESTAMPTZ
);
CREATE INDEX api_keys_tenant ON api_keys (tenant_id);

-- Robots: names are unique within a tenant; the credential is hashed like a key.
CREATE TABLE robots (
    id              UUID PRIMARY KEY,
    tenant_id       UUID NOT NULL REFERENCES tenants (id) ON DELETE CASCADE,
    name            TEXT NOT NULL CHECK (length(name) BETWEEN 1 AND 128),
    credential_hash TEXT NOT NULL,
    factsheet       JSONB,
    created_at      TIMESTAMPTZ NOT NULL DEFAULT now(),
    UNIQUE (tenant_id, name)
);

CREATE TABLE missions (
    id               UUID PRIMARY KEY,
    tenant_id        UUID NOT NULL REFERENCES tenants (id) ON DELETE CASCADE,
    robot_id         UUID NOT NULL REFERENCES robots (id) ON DELETE CASCADE,
    instruction      TEXT NOT NULL CHECK (length(instruction) BETWEEN 1 AND 4096),
    parameters       JSONB NOT NULL,
    state            TEXT NOT NULL DEFAULT 'queued'
                     CHECK (state IN ('queued', 'dispatched', 'running', 'paused',
                                      'succeeded', 'failed', 'cancelled')),
    failure_reason   TEXT NOT NULL DEFAULT '',
    current_sub_goal INTEGER NOT NULL DEFAULT 0,
    anchors          INTEGER NOT NULL DEFAULT 0,
    actions_used     INTEGER NOT NULL DEFAULT 0,
    cancel_requested BOOLEAN NOT NULL DEFAULT false,
    idempotency_key  TEXT CHECK (length(idempotency_key) BETWEEN 1 AND 256),
    seq              BIGINT GENERATED ALWAYS AS IDENTITY,
    created_at       TIMESTAMPTZ NOT NULL DEFAULT now(),
    updated_at       TIMESTAMPTZ NOT NULL DEFAULT now(),
    UNIQUE (tenant_id, idempotency_key)
);
CREATE INDEX missions_tenant_seq ON missions (tenant_id, seq);
CREATE INDEX missions_robot_state ON missions (robot_id, state);
-- One active mission per robot, enforced by the database too.
CREATE UNIQUE INDEX missions_one_active_per_robot ON missions (robot_id)
    WHERE state IN ('dispatched', 'running', 'paused');

CREATE TABLE mission_events (
    mission_id UUID NOT NULL REFERENCES missions (id) ON DELETE CASCADE,
    seq        BIGINT NOT NULL CHECK (seq >= 1),
    state      TEXT NOT NULL,
    message    TEXT NOT NULL CHECK (length(message) <= 4096),
    created_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    PRIMARY KEY (mission_id, seq)
);

-- The mission's anchor graph as the loop built it: anchors with one thumbnail view.
CREATE TABLE mission_anchors (
    mission_id     UUID NOT NULL REFERENCES missions (id) ON DELETE CASCADE,
    anchor_id      TEXT NOT NULL,
    description    TEXT NOT NULL DEFAULT '',
    thumbnail_jpeg BYTEA NOT NULL CHECK (octet_length(thumbnail_jpeg) <= 1048576),
    PRIMARY KEY (mission_id, anchor_id)
);

CREATE TABLE mission_edges (
    mission_id  UUID NOT NULL REFERENCES missions (id) ON DELETE CASCADE,
    ordinal     INTEGER NOT NULL,
    from_anchor TEXT NOT NULL,
    to_anchor   TEXT NOT NULL,
    actions     INTEGER NOT NULL,
    PRIMARY KEY (mission_id, ordinal)
);

CREATE TABLE audit_log (
    id         BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    tenant_id  UUID NOT NULL REFERENCES tenants (id) ON DELETE CASCADE,
    key_id     TEXT NOT NULL,
    action     TEXT NOT NULL,
    mission_id UUID,
    detail     TEXT NOT NULL DEFAULT '',
    created_at TIMESTAMPTZ NOT NULL DEFAULT now()
);
CREATE INDEX audit_log_tenant ON audit_log (tenant_id, id);

INSERT INTO navi_schema_component (component, version) VALUES ('missions', 1);
