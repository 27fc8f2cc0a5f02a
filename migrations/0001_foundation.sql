-- Foundation: which parts of the schema are installed. Later migrations add the
-- orchestrator's tables (sweeps, episodes, anchors, visits, edges, decisions, calls).
CREATE TABLE navi_schema_component (
    component    TEXT PRIMARY KEY,
    version      INTEGER NOT NULL CHECK (version > 0),
    installed_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

INSERT INTO navi_schema_component (component, version) VALUES ('foundation', 1);
