-- no-transaction
-- nDTW needs a reference path; an outside environment without one reports none, and
-- NULL is "not computed" (0 would claim a path far from the reference). SQLite
-- cannot drop a NOT NULL constraint in place: the table is rebuilt (SQLite's
-- documented procedure) with foreign keys off for the copy, a pragma that is a no-op
-- inside a transaction, hence the directive above. Dropping the old table must not
-- cascade to evaluator_trajectories, whose references then resolve to the new one
-- (crates/navi-store/tests/integration/sqlite_upgrade.rs).
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE results_new (
    job_id         INTEGER PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    attempt        INTEGER NOT NULL CHECK (attempt >= 0),
    worker         TEXT NOT NULL,
    success        INTEGER NOT NULL CHECK (success IN (0, 1)),
    oracle_success INTEGER NOT NULL CHECK (oracle_success IN (0, 1)),
    ne_m           REAL,
    spl            REAL NOT NULL,
    ndtw           REAL,
    path_length_m  REAL NOT NULL,
    actions        INTEGER NOT NULL CHECK (actions >= 0),
    wall_time_s    REAL NOT NULL,
    vlm_calls      INTEGER NOT NULL CHECK (vlm_calls >= 0),
    cost_usd       REAL NOT NULL,
    outcome        TEXT NOT NULL CHECK (json_valid(outcome)),
    error          TEXT,
    completed_at   INTEGER NOT NULL
);
INSERT INTO results_new SELECT job_id, attempt, worker, success, oracle_success, ne_m, spl,
    ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, error,
    completed_at FROM results;
DROP TABLE results;
ALTER TABLE results_new RENAME TO results;
UPDATE navi_schema_component SET version = 2 WHERE component = 'store';
COMMIT;
PRAGMA foreign_keys = ON;
