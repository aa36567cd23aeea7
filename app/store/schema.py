"""The SQLite schema of the store: one table per aggregate (robots, maps, datasets, models
with their names and aliases, costmaps) and the jobs with their events (:mod:`app.jobs`)."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS robots (
    name TEXT PRIMARY KEY, profile TEXT NOT NULL, updated TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS maps (
    id TEXT PRIMARY KEY, info TEXT NOT NULL, source TEXT NOT NULL, created TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY, info TEXT NOT NULL, created TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS model_names (
    name TEXT PRIMARY KEY, last_version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS models (
    name TEXT NOT NULL, version INTEGER NOT NULL, digest TEXT NOT NULL, card TEXT NOT NULL,
    size INTEGER NOT NULL, created TEXT NOT NULL, job TEXT, PRIMARY KEY (name, version));
CREATE TABLE IF NOT EXISTS aliases (
    name TEXT NOT NULL, alias TEXT NOT NULL, version INTEGER NOT NULL,
    PRIMARY KEY (name, alias), FOREIGN KEY (name, version) REFERENCES models ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS costmaps (
    id TEXT PRIMARY KEY, map_id TEXT NOT NULL REFERENCES maps ON DELETE CASCADE,
    model TEXT NOT NULL, info TEXT NOT NULL, created TEXT NOT NULL, UNIQUE (map_id, model));
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, spec TEXT NOT NULL, state TEXT NOT NULL,
    progress TEXT, result TEXT, error TEXT, attempt INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0, created TEXT NOT NULL, started TEXT,
    finished TEXT);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, created);
CREATE TABLE IF NOT EXISTS job_events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, job_id TEXT NOT NULL REFERENCES jobs ON DELETE CASCADE,
    event TEXT NOT NULL, data TEXT NOT NULL, created TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS job_events_job ON job_events (job_id, seq)
"""
