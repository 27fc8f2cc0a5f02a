-- nDTW (and SDTW, which the store does not keep) needs a reference path; an outside
-- environment without one reports none. NULL is "not computed", which 0 (a path
-- that never came near the reference) must not stand in for.
ALTER TABLE results ALTER COLUMN ndtw DROP NOT NULL;
UPDATE navi_schema_component SET version = 2 WHERE component = 'store';
