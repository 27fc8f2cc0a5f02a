-- The orchestrator's store: sweeps and their durable job queue, the per-cycle records
-- of every episode (sub-goals, anchors, visits with their views, edges with their
-- keyframes, decisions, reasoning calls, timings), one result row per job, and the
-- evaluator's trajectory (written by the runner only, never read by the agent).
-- The SQLite twin of this schema is migrations/sqlite/0001_store.sql.

CREATE TABLE sweeps (
    id           BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    label        TEXT NOT NULL CHECK (length(label) <= 256),
    config       JSONB NOT NULL,
    max_attempts INTEGER NOT NULL CHECK (max_attempts BETWEEN 1 AND 100),
    created_at   TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- One job per (episode, backbone, configuration). status: queued -> running -> done,
-- or back to queued on a released or expired lease, or failed when attempts run out.
CREATE TABLE jobs (
    id               BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    sweep_id         BIGINT NOT NULL REFERENCES sweeps (id) ON DELETE CASCADE,
    split            TEXT NOT NULL,
    episode_id       TEXT NOT NULL,
    backbone         TEXT NOT NULL,
    config_label     TEXT NOT NULL,
    config           JSONB NOT NULL,
    status           TEXT NOT NULL DEFAULT 'queued'
                     CHECK (status IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    max_attempts     INTEGER NOT NULL CHECK (max_attempts BETWEEN 1 AND 100),
    worker           TEXT,
    lease_token      UUID,
    lease_expires_at TIMESTAMPTZ,
    error            TEXT,
    updated_at       TIMESTAMPTZ NOT NULL DEFAULT now(),
    UNIQUE (sweep_id, split, episode_id, backbone, config_label),
    CHECK (status <> 'running' OR (lease_token IS NOT NULL AND lease_expires_at IS NOT NULL))
);
CREATE INDEX jobs_claimable ON jobs (sweep_id, status, id);

-- One committed select-move-verify cycle: its actions (for replay on resume) and the
-- loop's opaque snapshot. Everything below hangs off a cycle and goes with it.
CREATE TABLE cycles (
    job_id         BIGINT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    cycle          INTEGER NOT NULL CHECK (cycle >= 0),
    attempt        INTEGER NOT NULL CHECK (attempt >= 1),
    sub_goal_index INTEGER NOT NULL CHECK (sub_goal_index >= 0),
    actions        JSONB NOT NULL,
    snapshot       JSONB NOT NULL,
    committed_at   TIMESTAMPTZ NOT NULL DEFAULT now(),
    PRIMARY KEY (job_id, cycle)
);

CREATE TABLE sub_goals (
    job_id     BIGINT NOT NULL,
    cycle      INTEGER NOT NULL,
    idx        INTEGER NOT NULL CHECK (idx >= 0),
    text       TEXT NOT NULL,
    completion TEXT NOT NULL,
    terminal   BOOLEAN NOT NULL,
    PRIMARY KEY (job_id, idx),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE anchors (
    job_id      BIGINT NOT NULL,
    cycle       INTEGER NOT NULL,
    anchor_id   TEXT NOT NULL,
    description TEXT NOT NULL,
    -- the canonical visit descriptor (protobuf VisitDescriptor), for resume
    descriptor  BYTEA NOT NULL CHECK (octet_length(descriptor) <= 4194304),
    PRIMARY KEY (job_id, anchor_id),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

-- kind: 'anchor' (the visit that created the anchor) or the association of a later
-- visit ('same', 'new', 'ambiguous').
CREATE TABLE visits (
    job_id    BIGINT NOT NULL,
    cycle     INTEGER NOT NULL,
    seq       INTEGER NOT NULL CHECK (seq >= 0),
    anchor_id TEXT NOT NULL,
    kind      TEXT NOT NULL CHECK (kind IN ('anchor', 'same', 'new', 'ambiguous')),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE views (
    job_id     BIGINT NOT NULL,
    cycle      INTEGER NOT NULL,
    visit_seq  INTEGER NOT NULL,
    view_index INTEGER NOT NULL CHECK (view_index >= 0),
    jpeg       BYTEA NOT NULL CHECK (octet_length(jpeg) BETWEEN 4 AND 1048576),
    PRIMARY KEY (job_id, cycle, visit_seq, view_index),
    FOREIGN KEY (job_id, cycle, visit_seq) REFERENCES visits (job_id, cycle, seq) ON DELETE CASCADE
);

CREATE TABLE edges (
    job_id      BIGINT NOT NULL,
    cycle       INTEGER NOT NULL,
    seq         INTEGER NOT NULL CHECK (seq >= 0),
    from_anchor TEXT NOT NULL,
    to_anchor   TEXT NOT NULL,
    actions     JSONB NOT NULL,
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE keyframes (
    job_id    BIGINT NOT NULL,
    cycle     INTEGER NOT NULL,
    edge_seq  INTEGER NOT NULL,
    frame_idx INTEGER NOT NULL CHECK (frame_idx >= 0),
    jpeg      BYTEA NOT NULL CHECK (octet_length(jpeg) BETWEEN 4 AND 1048576),
    PRIMARY KEY (job_id, cycle, edge_seq, frame_idx),
    FOREIGN KEY (job_id, cycle, edge_seq) REFERENCES edges (job_id, cycle, seq) ON DELETE CASCADE
);

CREATE TABLE decisions (
    job_id    BIGINT NOT NULL,
    cycle     INTEGER NOT NULL,
    seq       INTEGER NOT NULL CHECK (seq >= 0),
    kind      TEXT NOT NULL,
    outcome   TEXT NOT NULL,
    rationale TEXT NOT NULL,
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE vlm_calls (
    job_id         BIGINT NOT NULL,
    cycle          INTEGER NOT NULL,
    seq            INTEGER NOT NULL CHECK (seq >= 0),
    call           TEXT NOT NULL,
    backbone       TEXT NOT NULL,
    model          TEXT NOT NULL,
    prompt_version TEXT NOT NULL,
    latency_ms     BIGINT NOT NULL CHECK (latency_ms >= 0),
    input_tokens   BIGINT NOT NULL CHECK (input_tokens >= 0),
    output_tokens  BIGINT NOT NULL CHECK (output_tokens >= 0),
    cost_usd       DOUBLE PRECISION NOT NULL CHECK (cost_usd >= 0),
    cache_hit      BOOLEAN NOT NULL,
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

-- Wall time of a phase of the cycle ('select', 'execute', 'anchor', 'verify',
-- 'backtrack', ...): the paper's latency table. steps: actions taken in the phase.
CREATE TABLE timings (
    job_id  BIGINT NOT NULL,
    cycle   INTEGER NOT NULL,
    seq     INTEGER NOT NULL CHECK (seq >= 0),
    phase   TEXT NOT NULL,
    wall_ms BIGINT NOT NULL CHECK (wall_ms >= 0),
    steps   BIGINT NOT NULL CHECK (steps >= 0),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

-- Exactly one result per job (the primary key): a finished episode's metrics, or the
-- error that ended it, or the give-up when its attempts ran out.
CREATE TABLE results (
    job_id         BIGINT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    attempt        INTEGER NOT NULL CHECK (attempt >= 0),
    worker         TEXT NOT NULL,
    success        BOOLEAN NOT NULL,
    oracle_success BOOLEAN NOT NULL,
    ne_m           DOUBLE PRECISION,
    spl            DOUBLE PRECISION NOT NULL,
    ndtw           DOUBLE PRECISION NOT NULL,
    path_length_m  DOUBLE PRECISION NOT NULL,
    actions        BIGINT NOT NULL CHECK (actions >= 0),
    wall_time_s    DOUBLE PRECISION NOT NULL,
    vlm_calls      BIGINT NOT NULL CHECK (vlm_calls >= 0),
    cost_usd       DOUBLE PRECISION NOT NULL,
    outcome        JSONB NOT NULL,
    error          TEXT,
    completed_at   TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- The evaluator's view of the episode (poses, reference path). Evaluation side only:
-- written by the runner with the result, read by reports, never by the loop.
CREATE TABLE evaluator_trajectories (
    job_id     BIGINT PRIMARY KEY REFERENCES results (job_id) ON DELETE CASCADE,
    trajectory JSONB NOT NULL
);

INSERT INTO navi_schema_component (component, version) VALUES ('store', 1);
