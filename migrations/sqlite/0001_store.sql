-- The SQLite twin of migrations/0002_store.sql (the embedded store for a machine
-- without Postgres). Times are unix milliseconds; JSON is TEXT; booleans are 0/1.

CREATE TABLE navi_schema_component (
    component    TEXT PRIMARY KEY,
    version      INTEGER NOT NULL CHECK (version > 0),
    installed_at INTEGER NOT NULL DEFAULT (CAST(unixepoch('subsec') * 1000 AS INTEGER))
);

CREATE TABLE sweeps (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    label        TEXT NOT NULL CHECK (length(label) <= 256),
    config       TEXT NOT NULL CHECK (json_valid(config)),
    max_attempts INTEGER NOT NULL CHECK (max_attempts BETWEEN 1 AND 100),
    created_at   INTEGER NOT NULL
);

CREATE TABLE jobs (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    sweep_id         INTEGER NOT NULL REFERENCES sweeps (id) ON DELETE CASCADE,
    split            TEXT NOT NULL,
    episode_id       TEXT NOT NULL,
    backbone         TEXT NOT NULL,
    config_label     TEXT NOT NULL,
    config           TEXT NOT NULL CHECK (json_valid(config)),
    status           TEXT NOT NULL DEFAULT 'queued'
                     CHECK (status IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    max_attempts     INTEGER NOT NULL CHECK (max_attempts BETWEEN 1 AND 100),
    worker           TEXT,
    lease_token      TEXT,
    lease_expires_at INTEGER,
    error            TEXT,
    updated_at       INTEGER NOT NULL,
    UNIQUE (sweep_id, split, episode_id, backbone, config_label),
    CHECK (status <> 'running' OR (lease_token IS NOT NULL AND lease_expires_at IS NOT NULL))
);
CREATE INDEX jobs_claimable ON jobs (sweep_id, status, id);

CREATE TABLE cycles (
    job_id         INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    cycle          INTEGER NOT NULL CHECK (cycle >= 0),
    attempt        INTEGER NOT NULL CHECK (attempt >= 1),
    sub_goal_index INTEGER NOT NULL CHECK (sub_goal_index >= 0),
    actions        TEXT NOT NULL CHECK (json_valid(actions)),
    snapshot       TEXT NOT NULL CHECK (json_valid(snapshot)),
    committed_at   INTEGER NOT NULL,
    PRIMARY KEY (job_id, cycle)
);

CREATE TABLE sub_goals (
    job_id     INTEGER NOT NULL,
    cycle      INTEGER NOT NULL,
    idx        INTEGER NOT NULL CHECK (idx >= 0),
    text       TEXT NOT NULL,
    completion TEXT NOT NULL,
    terminal   INTEGER NOT NULL CHECK (terminal IN (0, 1)),
    PRIMARY KEY (job_id, idx),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE anchors (
    job_id      INTEGER NOT NULL,
    cycle       INTEGER NOT NULL,
    anchor_id   TEXT NOT NULL,
    description TEXT NOT NULL,
    -- the canonical visit descriptor (protobuf VisitDescriptor), for resume
    descriptor  BLOB NOT NULL CHECK (length(descriptor) <= 4194304),
    PRIMARY KEY (job_id, anchor_id),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE visits (
    job_id    INTEGER NOT NULL,
    cycle     INTEGER NOT NULL,
    seq       INTEGER NOT NULL CHECK (seq >= 0),
    anchor_id TEXT NOT NULL,
    kind      TEXT NOT NULL CHECK (kind IN ('anchor', 'same', 'new', 'ambiguous')),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE views (
    job_id     INTEGER NOT NULL,
    cycle      INTEGER NOT NULL,
    visit_seq  INTEGER NOT NULL,
    view_index INTEGER NOT NULL CHECK (view_index >= 0),
    jpeg       BLOB NOT NULL CHECK (length(jpeg) BETWEEN 4 AND 1048576),
    PRIMARY KEY (job_id, cycle, visit_seq, view_index),
    FOREIGN KEY (job_id, cycle, visit_seq) REFERENCES visits (job_id, cycle, seq) ON DELETE CASCADE
);

CREATE TABLE edges (
    job_id      INTEGER NOT NULL,
    cycle       INTEGER NOT NULL,
    seq         INTEGER NOT NULL CHECK (seq >= 0),
    from_anchor TEXT NOT NULL,
    to_anchor   TEXT NOT NULL,
    actions     TEXT NOT NULL CHECK (json_valid(actions)),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE keyframes (
    job_id    INTEGER NOT NULL,
    cycle     INTEGER NOT NULL,
    edge_seq  INTEGER NOT NULL,
    frame_idx INTEGER NOT NULL CHECK (frame_idx >= 0),
    jpeg      BLOB NOT NULL CHECK (length(jpeg) BETWEEN 4 AND 1048576),
    PRIMARY KEY (job_id, cycle, edge_seq, frame_idx),
    FOREIGN KEY (job_id, cycle, edge_seq) REFERENCES edges (job_id, cycle, seq) ON DELETE CASCADE
);

CREATE TABLE decisions (
    job_id    INTEGER NOT NULL,
    cycle     INTEGER NOT NULL,
    seq       INTEGER NOT NULL CHECK (seq >= 0),
    kind      TEXT NOT NULL,
    outcome   TEXT NOT NULL,
    rationale TEXT NOT NULL,
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE vlm_calls (
    job_id         INTEGER NOT NULL,
    cycle          INTEGER NOT NULL,
    seq            INTEGER NOT NULL CHECK (seq >= 0),
    call           TEXT NOT NULL,
    backbone       TEXT NOT NULL,
    model          TEXT NOT NULL,
    prompt_version TEXT NOT NULL,
    latency_ms     INTEGER NOT NULL CHECK (latency_ms >= 0),
    input_tokens   INTEGER NOT NULL CHECK (input_tokens >= 0),
    output_tokens  INTEGER NOT NULL CHECK (output_tokens >= 0),
    cost_usd       REAL NOT NULL CHECK (cost_usd >= 0),
    cache_hit      INTEGER NOT NULL CHECK (cache_hit IN (0, 1)),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE timings (
    job_id  INTEGER NOT NULL,
    cycle   INTEGER NOT NULL,
    seq     INTEGER NOT NULL CHECK (seq >= 0),
    phase   TEXT NOT NULL,
    wall_ms INTEGER NOT NULL CHECK (wall_ms >= 0),
    steps   INTEGER NOT NULL CHECK (steps >= 0),
    PRIMARY KEY (job_id, cycle, seq),
    FOREIGN KEY (job_id, cycle) REFERENCES cycles (job_id, cycle) ON DELETE CASCADE
);

CREATE TABLE results (
    job_id         INTEGER PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    attempt        INTEGER NOT NULL CHECK (attempt >= 0),
    worker         TEXT NOT NULL,
    success        INTEGER NOT NULL CHECK (success IN (0, 1)),
    oracle_success INTEGER NOT NULL CHECK (oracle_success IN (0, 1)),
    ne_m           REAL,
    spl            REAL NOT NULL,
    ndtw           REAL NOT NULL,
    path_length_m  REAL NOT NULL,
    actions        INTEGER NOT NULL CHECK (actions >= 0),
    wall_time_s    REAL NOT NULL,
    vlm_calls      INTEGER NOT NULL CHECK (vlm_calls >= 0),
    cost_usd       REAL NOT NULL,
    outcome        TEXT NOT NULL CHECK (json_valid(outcome)),
    error          TEXT,
    completed_at   INTEGER NOT NULL
);

CREATE TABLE evaluator_trajectories (
    job_id     INTEGER PRIMARY KEY REFERENCES results (job_id) ON DELETE CASCADE,
    trajectory TEXT NOT NULL CHECK (json_valid(trajectory))
);

INSERT INTO navi_schema_component (component, version) VALUES ('store', 1);
