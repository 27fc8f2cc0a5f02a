//! Typed configuration from `NAVI_*` environment variables, optionally layered over a
//! `KEY=VALUE` file named by `NAVI_CONFIG_FILE` (the environment wins).
//!
//! Each service reads its own section (`NAVI_SIM_*`, `NAVI_PLACE_*`, ...) through a
//! [`Section`], which records every key it reads; [`Section::finish`] then rejects
//! any variable of that section that nobody read, so a typo fails at start instead of
//! being ignored. [`EnvSource::check_known`] rejects `NAVI_*` variables that belong to
//! no section at all, and [`EnvSource::check_scope`] those of sections the binary
//! does not read (deployment checks use it). Errors name the variable.

use crate::secret::Secret;
use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

/// Sections a `NAVI_<SECTION>_*` variable may belong to.
/// Each is read by one binary: the five services (`BACKBONE` by reasoning too), the
/// VLM emulator and `navi-robot`.
pub const SECTIONS: [&str; 8] = [
    "SIM",
    "PERCEPTION",
    "LOCALNAV",
    "PLACE",
    "REASONING",
    "EMULATOR",
    "ROBOT",
    "BACKBONE",
];

/// Variables shared by every service.
pub const GLOBALS: [&str; 6] = [
    "NAVI_LOG",
    "NAVI_LOG_FORMAT",
    "NAVI_OTLP_ENDPOINT",
    "NAVI_CONFIG_FILE",
    "NAVI_DATABASE_URL",
    "NAVI_REDIS_URL",
];

/// Variables that Navi's client commands read (the `navi` operator's API key, the
/// sweep worker's metrics address, the test suite's `NAVI_TEST_*`); an entry ending
/// in `_` admits every variable it prefixes. Every binary accepts them, with the
/// globals and the known sections, so that one shell environment, or one config
/// file, can start any two Navi programs: a binary rejects only what no Navi program
/// reads, and its own section's misspellings ([`Section::finish`]).
pub const CLIENT_VARS: [&str; 3] = ["NAVI_API_KEY", "NAVI_WORKER_METRICS_LISTEN", "NAVI_TEST_"];

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConfigError {
    #[error("{var}={value:?} is invalid: expected {expected}")]
    Malformed {
        var: String,
        value: String,
        expected: String,
    },
    #[error("{var} is not a known setting{hint}")]
    Unknown { var: String, hint: String },
    #[error("{var} is required")]
    Missing { var: String },
    #[error("config file {path}: line {line}: {reason}")]
    File {
        path: String,
        line: usize,
        reason: String,
    },
}

/// Where settings come from: the process environment over an optional file.
#[derive(Debug, Clone, Default)]
pub struct EnvSource {
    vars: BTreeMap<String, String>,
}

impl EnvSource {
    /// The process environment, over the file `NAVI_CONFIG_FILE` names (if any).
    pub fn from_process() -> Result<Self, ConfigError> {
        Self::layered(
            std::env::vars_os()
                .filter_map(|(k, v)| Some((k.into_string().ok()?, v.into_string().ok()?))),
        )
    }

    /// `env` (only its `NAVI_*` variables) over the file its `NAVI_CONFIG_FILE` names.
    pub fn layered(env: impl IntoIterator<Item = (String, String)>) -> Result<Self, ConfigError> {
        let env: BTreeMap<String, String> = env
            .into_iter()
            .filter(|(k, _)| k.starts_with("NAVI_"))
            .collect();
        let mut vars = match env.get("NAVI_CONFIG_FILE") {
            Some(path) => parse_file(Path::new(path))?,
            None => BTreeMap::new(),
        };
        vars.extend(env);
        Ok(EnvSource { vars })
    }

    /// Settings from explicit pairs (tests, embedding).
    pub fn from_pairs<K: Into<String>, V: Into<String>>(
        pairs: impl IntoIterator<Item = (K, V)>,
    ) -> Self {
        EnvSource {
            vars: pairs
                .into_iter()
                .map(|(k, v)| (k.into(), v.into()))
                .collect(),
        }
    }

    pub fn get(&self, var: &str) -> Option<&str> {
        self.vars.get(var).map(String::as_str)
    }

    /// Opens the section `NAVI_<name>_`.
    pub fn section(&self, name: &str) -> Section<'_> {
        Section {
            source: self,
            prefix: format!("NAVI_{name}_"),
            used: RefCell::new(BTreeSet::new()),
        }
    }

    /// Rejects `NAVI_*` variables that no Navi program reads: neither global, nor a
    /// client's ([`CLIENT_VARS`]), nor in a known section.
    pub fn check_known(&self) -> Result<(), ConfigError> {
        self.check_known_with(&[])
    }

    /// [`check_known`](EnvSource::check_known) for a binary that also reads `extra`
    /// variables of its own; an entry ending in `_` admits every variable it
    /// prefixes.
    pub fn check_known_with(&self, extra: &[&str]) -> Result<(), ConfigError> {
        let own = |var: &str| {
            extra
                .iter()
                .chain(CLIENT_VARS.iter())
                .any(|e| var == *e || (e.ends_with('_') && var.starts_with(e)))
        };
        for var in self.vars.keys() {
            if GLOBALS.contains(&var.as_str()) || own(var) {
                continue;
            }
            let rest = &var["NAVI_".len()..];
            let in_section = SECTIONS
                .iter()
                .any(|s| rest.strip_prefix(s).is_some_and(|r| r.starts_with('_')));
            if !in_section {
                return Err(ConfigError::Unknown {
                    var: var.clone(),
                    hint: format!(
                        " (globals: {}{}; sections: NAVI_<{}>_*)",
                        GLOBALS.join(", "),
                        extra
                            .iter()
                            .chain(CLIENT_VARS.iter())
                            .map(|e| format!(", {e}"))
                            .collect::<String>(),
                        SECTIONS.join("|")
                    ),
                });
            }
        }
        Ok(())
    }

    /// Rejects `NAVI_*` variables that one binary never reads: anything but the
    /// globals and the variables of `sections` (that binary's own). [`check_known`]
    /// accepts every known section, which a config file shared by several services
    /// needs; a deployment that gives one service another's variable (say
    /// `NAVI_SIM_SEED` on the place container) has made a mistake only this sees.
    ///
    /// [`check_known`]: EnvSource::check_known
    pub fn check_scope(&self, sections: &[&str]) -> Result<(), ConfigError> {
        self.check_known()?;
        for var in self.vars.keys() {
            if GLOBALS.contains(&var.as_str()) {
                continue;
            }
            let rest = &var["NAVI_".len()..];
            let mine = sections
                .iter()
                .any(|s| rest.strip_prefix(s).is_some_and(|r| r.starts_with('_')));
            if !mine {
                let scope = if sections.is_empty() {
                    "only the globals".to_string()
                } else {
                    sections
                        .iter()
                        .map(|s| format!("NAVI_{s}_*"))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                return Err(ConfigError::Unknown {
                    var: var.clone(),
                    hint: format!(" for this binary, which reads {scope} and the globals"),
                });
            }
        }
        Ok(())
    }
}

fn parse_file(path: &Path) -> Result<BTreeMap<String, String>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::File {
        path: path.display().to_string(),
        line: 0,
        reason: e.to_string(),
    })?;
    let mut vars = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((k, v)) = line.split_once('=') else {
            return Err(ConfigError::File {
                path: path.display().to_string(),
                line: i + 1,
                reason: "expected KEY=VALUE".into(),
            });
        };
        let k = k.trim();
        if !k.starts_with("NAVI_") {
            return Err(ConfigError::File {
                path: path.display().to_string(),
                line: i + 1,
                reason: format!("{k} does not start with NAVI_"),
            });
        }
        vars.insert(k.to_string(), v.trim().trim_matches('"').to_string());
    }
    Ok(vars)
}

/// One service's settings. Read every key, then call [`Section::finish`].
pub struct Section<'a> {
    source: &'a EnvSource,
    prefix: String,
    used: RefCell<BTreeSet<String>>,
}

impl Section<'_> {
    fn var(&self, key: &str) -> String {
        let var = format!("{}{key}", self.prefix);
        self.used.borrow_mut().insert(var.clone());
        var
    }

    /// A typed value, or `default` when unset.
    pub fn get<T: FromStr>(&self, key: &str, default: T) -> Result<T, ConfigError> {
        Ok(self.opt(key)?.unwrap_or(default))
    }

    /// A typed value, or None when unset (an empty value counts as unset).
    pub fn opt<T: FromStr>(&self, key: &str) -> Result<Option<T>, ConfigError> {
        let var = self.var(key);
        match self.source.get(&var) {
            None => Ok(None),
            Some(v) if v.trim().is_empty() => Ok(None),
            Some(v) => v
                .trim()
                .parse()
                .map(Some)
                .map_err(|_| ConfigError::Malformed {
                    var,
                    value: v.to_string(),
                    expected: std::any::type_name::<T>()
                        .rsplit("::")
                        .next()
                        .unwrap_or("a value")
                        .to_string(),
                }),
        }
    }

    /// A value that must be set.
    pub fn require<T: FromStr>(&self, key: &str) -> Result<T, ConfigError> {
        self.opt(key)?.ok_or_else(|| ConfigError::Missing {
            var: format!("{}{key}", self.prefix),
        })
    }

    /// A number within `[min, max]`.
    pub fn bounded<T: FromStr + PartialOrd + std::fmt::Display + Copy>(
        &self,
        key: &str,
        default: T,
        min: T,
        max: T,
    ) -> Result<T, ConfigError> {
        let v = self.get(key, default)?;
        if v < min || v > max {
            return Err(ConfigError::Malformed {
                var: format!("{}{key}", self.prefix),
                value: v.to_string(),
                expected: format!("a value between {min} and {max}"),
            });
        }
        Ok(v)
    }

    /// A duration given in milliseconds (`*_MS` keys).
    pub fn millis(&self, key: &str, default: Duration) -> Result<Duration, ConfigError> {
        let ms: u64 = self.get(key, default.as_millis() as u64)?;
        Ok(Duration::from_millis(ms))
    }

    /// Marks `key` as read without parsing it here: for settings another parser
    /// reads (a clap argument with `env = "NAVI_..."`), so that [`Section::finish`]
    /// still rejects every other variable of the section.
    pub fn accept(&self, key: &str) {
        self.var(key);
    }

    pub fn secret(&self, key: &str) -> Option<Secret> {
        let var = self.var(key);
        self.source.get(&var).map(Secret::new)
    }

    /// Fails on any variable of this section that was never read.
    pub fn finish(self) -> Result<(), ConfigError> {
        let used = self.used.borrow();
        for var in self.source.vars.keys() {
            if var.starts_with(&self.prefix) && !used.contains(var) {
                let known: Vec<&str> = used.iter().map(String::as_str).collect();
                return Err(ConfigError::Unknown {
                    var: var.clone(),
                    hint: format!(" (known: {})", known.join(", ")),
                });
            }
        }
        Ok(())
    }
}

/// How logs are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Text,
    Json,
}

impl FromStr for LogFormat {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "text" => Ok(LogFormat::Text),
            "json" => Ok(LogFormat::Json),
            _ => Err(()),
        }
    }
}

/// Settings every service shares.
#[derive(Debug, Clone)]
pub struct GlobalConfig {
    /// An `EnvFilter` directive, e.g. `info,navi_sim=debug`.
    pub log: String,
    pub log_format: LogFormat,
    pub otlp_endpoint: Option<String>,
    pub database_url: Option<Secret>,
    pub redis_url: Option<String>,
}

impl GlobalConfig {
    pub fn from_source(src: &EnvSource) -> Result<Self, ConfigError> {
        let log_format = match src.get("NAVI_LOG_FORMAT") {
            None => LogFormat::Text,
            Some(v) => v.parse().map_err(|()| ConfigError::Malformed {
                var: "NAVI_LOG_FORMAT".into(),
                value: v.into(),
                expected: "text or json".into(),
            })?,
        };
        Ok(GlobalConfig {
            log: src.get("NAVI_LOG").unwrap_or("info").to_string(),
            log_format,
            otlp_endpoint: src
                .get("NAVI_OTLP_ENDPOINT")
                .filter(|s| !s.is_empty())
                .map(str::to_string),
            database_url: src.get("NAVI_DATABASE_URL").map(Secret::new),
            redis_url: src.get("NAVI_REDIS_URL").map(str::to_string),
        })
    }
}

/// The gRPC server settings of one service: `NAVI_<S>_LISTEN`, `_MAX_MESSAGE_BYTES`,
/// `_REQUEST_TIMEOUT_MS`, `_CONCURRENCY_PER_CONNECTION`, and `_METRICS_LISTEN` (where
/// Prometheus scrapes `GET /metrics`; no metrics endpoint when unset).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerConfig {
    pub listen: SocketAddr,
    pub metrics_listen: Option<SocketAddr>,
    pub max_message_bytes: usize,
    pub request_timeout: Duration,
    pub concurrency_per_connection: usize,
}

impl ServerConfig {
    pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 8 * 1024 * 1024;

    pub fn from_section(section: &Section<'_>, default_port: u16) -> Result<Self, ConfigError> {
        Ok(ServerConfig {
            listen: section.get("LISTEN", SocketAddr::from(([127, 0, 0, 1], default_port)))?,
            metrics_listen: section.opt("METRICS_LISTEN")?,
            max_message_bytes: section.bounded(
                "MAX_MESSAGE_BYTES",
                Self::DEFAULT_MAX_MESSAGE_BYTES,
                1024,
                256 * 1024 * 1024,
            )?,
            request_timeout: section.millis("REQUEST_TIMEOUT_MS", Duration::from_secs(60))?,
            concurrency_per_connection: section.bounded(
                "CONCURRENCY_PER_CONNECTION",
                256,
                1,
                65_536,
            )?,
        })
    }

    /// Defaults on an ephemeral loopback port (tests, the all-in-one binary).
    pub fn ephemeral() -> Self {
        ServerConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            metrics_listen: None,
            max_message_bytes: Self::DEFAULT_MAX_MESSAGE_BYTES,
            request_timeout: Duration::from_secs(60),
            concurrency_per_connection: 256,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn src(pairs: &[(&str, &str)]) -> EnvSource {
        EnvSource::from_pairs(pairs.iter().copied())
    }

    #[test]
    fn typed_values_and_defaults() {
        let s = src(&[
            ("NAVI_SIM_LISTEN", "0.0.0.0:7001"),
            ("NAVI_SIM_MAX_MESSAGE_BYTES", "2048"),
        ]);
        let section = s.section("SIM");
        let cfg = ServerConfig::from_section(&section, 50051).expect("valid");
        section.finish().expect("all read");
        assert_eq!(cfg.listen.port(), 7001);
        assert_eq!(cfg.max_message_bytes, 2048);
        assert_eq!(cfg.request_timeout, Duration::from_secs(60));
    }

    #[test]
    fn errors_name_the_variable() {
        let cases: &[(&[(&str, &str)], &str)] = &[
            (&[("NAVI_SIM_LISTEN", "nowhere")], "NAVI_SIM_LISTEN"),
            (
                &[("NAVI_SIM_MAX_MESSAGE_BYTES", "-3")],
                "NAVI_SIM_MAX_MESSAGE_BYTES",
            ),
            (
                &[("NAVI_SIM_MAX_MESSAGE_BYTES", "12")],
                "NAVI_SIM_MAX_MESSAGE_BYTES",
            ),
            (
                &[("NAVI_SIM_REQUEST_TIMEOUT_MS", "1.5s")],
                "NAVI_SIM_REQUEST_TIMEOUT_MS",
            ),
            (&[("NAVI_SIM_LISTNE", "0.0.0.0:1")], "NAVI_SIM_LISTNE"),
        ];
        for (pairs, var) in cases {
            let s = src(pairs);
            let section = s.section("SIM");
            let err = ServerConfig::from_section(&section, 1)
                .err()
                .or_else(|| section.finish().err())
                .expect("must fail");
            assert!(err.to_string().contains(var), "{err} should name {var}");
        }
    }

    #[test]
    fn unknown_sections_and_globals_are_rejected() {
        assert!(
            src(&[("NAVI_LOG", "debug"), ("NAVI_SIM_X", "1")])
                .check_known()
                .is_ok()
        );
        let err = src(&[("NAVI_SIMULATOR_PORT", "1")])
            .check_known()
            .expect_err("unknown");
        assert!(err.to_string().contains("NAVI_SIMULATOR_PORT"));
        let err = src(&[("NAVI_LOGS", "1")])
            .check_known()
            .expect_err("unknown");
        assert!(err.to_string().contains("NAVI_LOGS"));
    }

    #[test]
    fn a_binary_may_name_its_own_extra_variables() {
        let s = src(&[("NAVI_WIDGET", "k"), ("NAVI_GADGET_COLOUR", "red")]);
        assert!(s.check_known_with(&["NAVI_WIDGET", "NAVI_GADGET_"]).is_ok());
        let err = s.check_known_with(&["NAVI_GADGET_"]).expect_err("widget");
        assert!(err.to_string().contains("NAVI_WIDGET"), "{err}");
        let err = src(&[("NAVI_WIDGETS", "k")])
            .check_known_with(&["NAVI_WIDGET"])
            .expect_err("a near miss is not the variable");
        assert!(err.to_string().contains("NAVI_WIDGETS"), "{err}");
    }

    /// One shell (or one config file) that starts two Navi programs: each accepts
    /// the other's section and the client commands' variables, and still rejects a
    /// variable no Navi program reads, and a misspelling in its own section.
    #[test]
    fn one_environment_serves_every_binary() {
        let shared = src(&[
            ("NAVI_SIM_SEED", "7"),
            ("NAVI_PLACE_WORKERS", "2"),
            ("NAVI_EMULATOR_SEED", "7"),
            ("NAVI_ROBOT_ID", "r1"),
            ("NAVI_API_KEY", "k"),
            ("NAVI_WORKER_METRICS_LISTEN", "127.0.0.1:0"),
            ("NAVI_TEST_REDIS_URL", "redis://r"),
        ]);
        assert!(shared.check_known().is_ok());
        let place = shared.section("PLACE");
        let _ = place.get::<u32>("WORKERS", 1);
        assert!(place.finish().is_ok(), "place ignores the other sections");
        let err = src(&[("NAVI_API_KEYS", "k")])
            .check_known()
            .expect_err("no program reads it");
        assert!(err.to_string().contains("NAVI_API_KEYS"), "{err}");
        let typo = src(&[("NAVI_SIM_SEED", "7"), ("NAVI_PLACE_WORKRES", "2")]);
        assert!(typo.check_known().is_ok());
        let place = typo.section("PLACE");
        let _ = place.get::<u32>("WORKERS", 1);
        let err = place.finish().expect_err("own misspelling");
        assert!(err.to_string().contains("NAVI_PLACE_WORKRES"), "{err}");
        // A deployment still gives each container only its own variables.
        assert!(shared.check_scope(&["PLACE"]).is_err());
    }

    #[test]
    fn a_binary_accepts_only_its_own_sections() {
        let s = src(&[
            ("NAVI_LOG", "info"),
            ("NAVI_REDIS_URL", "redis://r"),
            ("NAVI_PLACE_WORKERS", "2"),
        ]);
        assert!(s.check_scope(&["PLACE"]).is_ok());
        let err = s.check_scope(&["SIM"]).expect_err("place var on sim");
        assert!(err.to_string().contains("NAVI_PLACE_WORKERS"), "{err}");
        assert!(err.to_string().contains("NAVI_SIM_*"), "{err}");
        let err = s.check_scope(&[]).expect_err("only globals");
        assert!(err.to_string().contains("NAVI_PLACE_WORKERS"), "{err}");
        // a prefix of a section name is not the section
        let err = src(&[("NAVI_SIMX_A", "1")])
            .check_scope(&["SIM"])
            .expect_err("unknown");
        assert!(err.to_string().contains("NAVI_SIMX_A"), "{err}");
    }

    #[test]
    fn accepted_keys_pass_finish() {
        let s = src(&[("NAVI_EMULATOR_SEED", "7"), ("NAVI_EMULATOR_SEDE", "7")]);
        let section = s.section("EMULATOR");
        section.accept("SEED");
        let err = section.finish().expect_err("typo");
        assert!(err.to_string().contains("NAVI_EMULATOR_SEDE"), "{err}");
    }

    #[test]
    fn log_format_is_validated() {
        let err = GlobalConfig::from_source(&src(&[("NAVI_LOG_FORMAT", "yaml")])).expect_err("bad");
        assert!(err.to_string().contains("NAVI_LOG_FORMAT"));
        let ok = GlobalConfig::from_source(&src(&[("NAVI_LOG_FORMAT", "json")])).expect("ok");
        assert_eq!(ok.log_format, LogFormat::Json);
    }

    #[test]
    fn secrets_are_redacted_in_debug() {
        let s = src(&[("NAVI_DATABASE_URL", "postgres://u:hunter2@h/db")]);
        let g = GlobalConfig::from_source(&s).expect("ok");
        assert!(!format!("{g:?}").contains("hunter2"));
    }
}
