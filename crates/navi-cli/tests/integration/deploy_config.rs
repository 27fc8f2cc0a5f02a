//! The deployment files against the code: compose.yaml, deploy/docker/Dockerfile and
//! the Kubernetes manifests under deploy/k8s. Every container that runs a Navi binary
//! is checked with that binary's own definitions:
//!
//! - the binary is one of the workspace's, and its arguments are accepted: `navi` by
//!   its real clap definition (`navi_cli::cli::Cli`), `navi-sim`, `navi-perception`
//!   and `navi-localnav` by running them with `--help` appended, the VLM emulator by
//!   running it with `--check-config` (arguments and environment), `navi-place` and
//!   `navi-reasoning` take none;
//! - every `NAVI_*` variable it gets is one that binary reads ([`EnvSource::
//!   check_scope`]: the globals and its own sections), and the service's own config
//!   reader accepts the values (unknown keys of its section, malformed values);
//! - a service listens on 0.0.0.0 at the port the file exposes and health-checks, and
//!   every URL another container uses for it names that port (and, in Kubernetes,
//!   goes through a Service whose target is that port and is admitted by a
//!   NetworkPolicy).
//!
//! So a renamed flag, variable or port makes this test fail. `checker_catches_renames`
//! proves that on altered copies of compose.yaml.
//!
//! The binaries other than `navi` are taken from the target directory (as in
//! processes.rs): `cargo test --workspace` builds them.

use navi_service::{EnvSource, GlobalConfig};
use serde_yaml::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn yaml_docs(text: &str, what: &str) -> Vec<Value> {
    use serde::Deserialize;
    serde_yaml::Deserializer::from_str(text)
        .map(|d| {
            let mut v = Value::deserialize(d).unwrap_or_else(|e| panic!("{what}: {e}"));
            v.apply_merge().unwrap_or_else(|e| panic!("{what}: {e}"));
            v
        })
        .filter(|v| !v.is_null())
        .collect()
}

fn yaml(rel: &str) -> Value {
    yaml_docs(&read(rel), rel)
        .into_iter()
        .next()
        .expect("a document")
}

fn s(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}

fn strings(v: &Value) -> Vec<String> {
    v.as_sequence()
        .map(|seq| seq.iter().filter_map(s).collect())
        .unwrap_or_default()
}

fn map_of(v: &Value) -> BTreeMap<String, String> {
    v.as_mapping()
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some((s(k)?, s(v).unwrap_or_default())))
                .collect()
        })
        .unwrap_or_default()
}

/// Every binary target of the workspace members (crates/*, services/*).
fn workspace_bins() -> BTreeSet<String> {
    let mut bins = BTreeSet::new();
    for dir in ["crates", "services"] {
        for entry in std::fs::read_dir(root().join(dir)).expect("members") {
            let pkg = entry.expect("entry").path();
            let Ok(manifest) = std::fs::read_to_string(pkg.join("Cargo.toml")) else {
                continue;
            };
            let (mut section, mut package, mut explicit) = (String::new(), None, Vec::new());
            for line in manifest.lines().map(str::trim) {
                if line.starts_with('[') {
                    section = line.to_string();
                    continue;
                }
                let Some(name) = line
                    .strip_prefix("name")
                    .map(str::trim_start)
                    .and_then(|r| r.strip_prefix('='))
                    .map(|r| r.trim().trim_matches('"').to_string())
                else {
                    continue;
                };
                match section.as_str() {
                    "[package]" => package = Some(name),
                    "[[bin]]" => explicit.push(name),
                    _ => {}
                }
            }
            if explicit.is_empty() && pkg.join("src/main.rs").exists() {
                explicit.extend(package);
            }
            if let Ok(rd) = std::fs::read_dir(pkg.join("src/bin")) {
                for f in rd.flatten() {
                    let p = f.path();
                    if p.extension().is_some_and(|e| e == "rs") {
                        explicit.extend(p.file_stem().map(|s| s.to_string_lossy().into_owned()));
                    }
                }
            }
            bins.extend(explicit);
        }
    }
    bins
}

/// A binary of this build: `navi` from Cargo, the others from the target directory.
fn binary(name: &str) -> Result<PathBuf, String> {
    if name == "navi" {
        return Ok(PathBuf::from(env!("CARGO_BIN_EXE_navi")));
    }
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let dir = exe
        .parent()
        .and_then(|p| p.parent())
        .ok_or("no target dir")?;
    let path = dir.join(name);
    if path.exists() {
        Ok(path)
    } else {
        Err(format!(
            "{} is missing: build the workspace's binaries (`cargo test --workspace` does)",
            path.display()
        ))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Proto {
    Grpc,
    Http,
}

/// One container running a Navi binary, as a deployment file describes it.
#[derive(Debug, Clone, Default)]
struct Container {
    origin: String,
    argv: Vec<String>,
    env: BTreeMap<String, String>,
    /// Ports the file exposes for it (compose `expose`/`ports`, k8s `containerPort`).
    ports: Vec<u16>,
    /// Names of those ports (Kubernetes).
    port_names: BTreeMap<String, u16>,
    /// Health probes (protocol, port); `None` when the file disables them.
    probes: Option<Vec<(Proto, u16)>>,
}

/// What a serving container listens on.
#[derive(Debug, Clone, Copy)]
struct Serving {
    listen: SocketAddr,
    proto: Proto,
    /// Where Prometheus scrapes `/metrics`, when not on `listen` itself.
    metrics: Option<SocketAddr>,
}

impl Serving {
    fn ports(&self) -> BTreeSet<u16> {
        std::iter::once(self.listen.port())
            .chain(self.metrics.map(|m| m.port()))
            .collect()
    }
}

/// The `--metrics-listen` of a `navi worker` container.
fn worker_metrics(c: &Container) -> Option<u16> {
    if c.argv.get(1).map(String::as_str) != Some("worker") {
        return None;
    }
    let i = c.argv.iter().position(|a| a == "--metrics-listen")?;
    c.argv
        .get(i + 1)?
        .parse::<SocketAddr>()
        .ok()
        .map(|a| a.port())
}

fn run_ok(mut cmd: Command) -> Result<(), String> {
    let out = cmd.output().map_err(|e| e.to_string())?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

/// The arguments, with the binary's own parser.
fn check_args(c: &Container, errs: &mut Vec<String>) {
    let (bin, args) = (&c.argv[0], &c.argv[1..]);
    let shown = c.argv.join(" ");
    let result = match bin.as_str() {
        "navi" => navi_cli::cli::Cli::try_parse_from_args(&c.argv).map(|_| ()),
        "navi-place" | "navi-reasoning" => {
            if args.is_empty() {
                Ok(())
            } else {
                Err(format!("{bin} takes no arguments (NAVI_* variables only)"))
            }
        }
        "navi-vlm-emulator" => binary(bin).and_then(|path| {
            let mut cmd = Command::new(path);
            cmd.args(args)
                .arg("--check-config")
                .env_clear()
                .envs(&c.env);
            run_ok(cmd)
        }),
        "navi-sim" | "navi-perception" | "navi-localnav" => binary(bin).and_then(|path| {
            let mut cmd = Command::new(path);
            cmd.args(args).arg("--help").env_clear();
            run_ok(cmd)
        }),
        other => Err(format!("no argument check for {other}")),
    };
    if let Err(e) = result {
        errs.push(format!("{}: `{shown}` is refused: {e}", c.origin));
    }
}

/// The `--listen` of the emulator's arguments, else its variable, else its default.
fn emulator_listen(c: &Container) -> Result<SocketAddr, String> {
    let mut it = c.argv.iter();
    let mut value = None;
    while let Some(a) = it.next() {
        if a == "--listen" {
            value = it.next().cloned();
        } else if let Some(v) = a.strip_prefix("--listen=") {
            value = Some(v.to_string());
        }
    }
    let v = value
        .or_else(|| c.env.get("NAVI_EMULATOR_LISTEN").cloned())
        .unwrap_or_else(|| "127.0.0.1:8088".into());
    v.parse()
        .map_err(|_| format!("emulator listen address {v:?}"))
}

/// The environment, with the binary's own config reader; what it serves on.
fn check_env(c: &Container, errs: &mut Vec<String>) -> Option<Serving> {
    let navi: Vec<(String, String)> = c
        .env
        .iter()
        .filter(|(k, _)| k.starts_with("NAVI_"))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let src = EnvSource::from_pairs(navi);
    let fail = |errs: &mut Vec<String>, e: String| {
        errs.push(format!("{}: {e}", c.origin));
        None
    };
    if src.get("NAVI_CONFIG_FILE").is_some() {
        return fail(
            errs,
            "NAVI_CONFIG_FILE cannot be checked here: set variables".into(),
        );
    }
    if let Err(e) = GlobalConfig::from_source(&src) {
        return fail(errs, e.to_string());
    }
    // The emulator's model id carries the navi-rules revision, and response-cache
    // keys carry the model id: a deployment naming an older id would serve answers
    // of older rules from the cache.
    if let Some(m) = src.get("NAVI_BACKBONE_EMULATOR_MODEL")
        && m != navi_reasoning::rules::emulator_model_id()
    {
        errs.push(format!(
            "{}: NAVI_BACKBONE_EMULATOR_MODEL is {m}, the emulator answers as {}",
            c.origin,
            navi_reasoning::rules::emulator_model_id()
        ));
    }
    let grpc = |server: navi_service::ServerConfig| {
        Some(Serving {
            listen: server.listen,
            proto: Proto::Grpc,
            metrics: server.metrics_listen,
        })
    };
    let bin = c.argv[0].as_str();
    let sections: &[&str] = match bin {
        "navi-sim" => &["SIM"],
        "navi-perception" => &["PERCEPTION"],
        "navi-localnav" => &["LOCALNAV"],
        "navi-place" => &["PLACE"],
        "navi-reasoning" => &["REASONING", "BACKBONE"],
        "navi-vlm-emulator" => &["EMULATOR"],
        _ => &[],
    };
    if let Err(e) = src.check_scope(sections) {
        return fail(errs, e.to_string());
    }
    let served = match bin {
        "navi-sim" => navi_sim::SimConfig::from_source(&src).map(|c| c.server),
        "navi-perception" => navi_perception::PerceptionConfig::from_source(&src).map(|c| c.server),
        "navi-localnav" => navi_localnav::LocalNavConfig::from_source(&src).map(|c| c.server),
        "navi-place" => navi_place::PlaceConfig::from_source(&src).map(|c| c.server),
        "navi-reasoning" => {
            return match navi_reasoning::ReasoningConfig::from_source(&src, &|k| {
                c.env.get(k).cloned()
            }) {
                Ok(cfg) => grpc(cfg.server),
                Err(e) => fail(errs, e.to_string()),
            };
        }
        "navi-vlm-emulator" => {
            return match emulator_listen(c) {
                Ok(listen) => Some(Serving {
                    listen,
                    proto: Proto::Http,
                    metrics: None,
                }),
                Err(e) => fail(errs, e),
            };
        }
        _ => return None,
    };
    match served {
        Ok(server) => grpc(server),
        Err(e) => fail(errs, e.to_string()),
    }
}

/// Everything about one container; returns what it serves, if anything.
fn check_container(
    c: &Container,
    bins: &BTreeSet<String>,
    errs: &mut Vec<String>,
) -> Option<Serving> {
    let Some(bin) = c.argv.first() else {
        errs.push(format!("{}: no command", c.origin));
        return None;
    };
    if !bins.contains(bin) {
        errs.push(format!(
            "{}: {bin} is not a binary of the workspace ({bins:?})",
            c.origin
        ));
        return None;
    }
    check_args(c, errs);
    let before = errs.len();
    let serving = check_env(c, errs);
    if errs.len() > before {
        // A configuration the binary refuses: what it would serve is unknown.
        return None;
    }
    match (serving, &c.probes) {
        (Some(sv), probes) => {
            for addr in std::iter::once(sv.listen).chain(sv.metrics) {
                if !addr.ip().is_unspecified() {
                    errs.push(format!(
                        "{}: listens on {addr}, which other containers cannot reach (use 0.0.0.0)",
                        c.origin
                    ));
                }
            }
            let port = sv.listen.port();
            let listening = sv.ports();
            if !c.ports.contains(&port) {
                errs.push(format!(
                    "{}: listens on port {port} but exposes {:?}",
                    c.origin, c.ports
                ));
            }
            for p in c.ports.iter().filter(|p| !listening.contains(p)) {
                errs.push(format!(
                    "{}: exposes port {p}, which it does not listen on ({listening:?})",
                    c.origin
                ));
            }
            match probes {
                None => errs.push(format!("{}: a service without a health check", c.origin)),
                Some(list) if list.is_empty() => {
                    errs.push(format!("{}: a service without a health check", c.origin))
                }
                Some(list) => {
                    for probe in list {
                        if *probe != (sv.proto, port) {
                            errs.push(format!(
                                "{}: health probe {probe:?} does not match the service ({:?} on {port})",
                                c.origin, sv.proto
                            ));
                        }
                    }
                }
            }
        }
        (None, Some(list)) if !list.is_empty() => errs.push(format!(
            "{}: health probes {list:?} on a container that serves nothing",
            c.origin
        )),
        (None, _) if !c.ports.is_empty() => errs.push(format!(
            "{}: exposes {:?} but serves nothing",
            c.origin, c.ports
        )),
        _ => {}
    }
    serving
}

/// The `host:port` endpoints named in a value: URLs (`scheme://[user@]host:port/...`)
/// and bare `host:port`, in comma- or space-separated lists and `name=URL` pairs.
fn endpoints(value: &str) -> Vec<(String, u16)> {
    let mut out = Vec::new();
    for part in value.split(|c: char| c == ',' || c.is_whitespace()) {
        let authority = match part.find("://") {
            Some(i) => {
                let rest = &part[i + 3..];
                let end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
                let auth = &rest[..end];
                auth.rsplit_once('@').map_or(auth, |(_, h)| h)
            }
            None => part.rsplit_once('=').map_or(part, |(_, v)| v),
        };
        if let Some((host, port)) = authority.rsplit_once(':')
            && let Ok(port) = port.parse::<u16>()
            && !host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.')
        {
            out.push((host.to_string(), port));
        }
    }
    out
}

fn container_endpoints(c: &Container) -> Vec<(String, u16)> {
    c.argv
        .iter()
        .chain(c.env.values())
        .flat_map(|v| endpoints(v))
        .collect()
}

/// The port of a `navi health` command (compose healthcheck / the image's).
fn health_probes(
    argv: &[String],
    env: &BTreeMap<String, String>,
) -> Result<Vec<(Proto, u16)>, String> {
    let cli = navi_cli::cli::Cli::try_parse_from_args(argv)?;
    let navi_cli::cli::Command::Health(args) = cli.command else {
        return Err(format!("`{}` is not `navi health`", argv.join(" ")));
    };
    let src = EnvSource::from_pairs(
        env.iter()
            .filter(|(k, _)| k.starts_with("NAVI_"))
            .map(|(k, v)| (k.clone(), v.clone())),
    );
    let probes = navi_cli::health::probes(&args, &src).map_err(|e| e.to_string())?;
    probes
        .into_iter()
        .map(|p| {
            let (proto, addr) = match p {
                navi_cli::health::Probe::Grpc(uri) => (Proto::Grpc, uri),
                navi_cli::health::Probe::Http(hostport) => (Proto::Http, hostport),
            };
            let port = endpoints(&addr)
                .first()
                .map(|(_, p)| *p)
                .ok_or_else(|| format!("no port in {addr}"))?;
            Ok((proto, port))
        })
        .collect()
}

// ------------------------------------------------------------------------------------
// compose.yaml

/// The health check of the image (deploy/docker/Dockerfile), `navi health` as argv.
fn image_healthcheck() -> Vec<String> {
    let docker = read("deploy/docker/Dockerfile");
    let line = docker
        .lines()
        .find(|l| l.starts_with("HEALTHCHECK"))
        .expect("the image has a HEALTHCHECK");
    let json = &line[line.find("CMD [").expect("exec form") + 4..];
    serde_json::from_str(json).expect("HEALTHCHECK CMD is a JSON array")
}

/// Ports the infrastructure containers of compose.yaml listen on: their images'
/// defaults, and the OpenTelemetry collector's from its config file.
fn infra_ports() -> BTreeMap<String, BTreeSet<u16>> {
    let collector = yaml("deploy/otel/collector.yaml");
    let port_of =
        |v: &Value| s(v).and_then(|e| e.rsplit_once(':').and_then(|(_, p)| p.parse::<u16>().ok()));
    let mut otel = BTreeSet::new();
    otel.extend(port_of(
        &collector["receivers"]["otlp"]["protocols"]["grpc"]["endpoint"],
    ));
    otel.extend(port_of(&collector["exporters"]["prometheus"]["endpoint"]));
    assert_eq!(
        otel.len(),
        2,
        "collector: OTLP/gRPC receiver and prometheus exporter"
    );
    BTreeMap::from([
        ("postgres".into(), BTreeSet::from([5432])),
        ("redis".into(), BTreeSet::from([6379])),
        ("jaeger".into(), BTreeSet::from([4317, 16686])),
        ("prometheus".into(), BTreeSet::from([9090])),
        ("grafana".into(), BTreeSet::from([3000])),
        ("otel-collector".into(), otel),
    ])
}

fn compose_container(name: &str, svc: &Value, errs: &mut Vec<String>) -> Option<Container> {
    if !s(&svc["image"]).is_some_and(|i| i.starts_with("navi:")) {
        return None;
    }
    let origin = format!("compose.yaml service {name}");
    if !svc["command"].is_sequence() {
        errs.push(format!("{origin}: command must be a list (exec form)"));
        return None;
    }
    let argv = strings(&svc["command"]);
    let env = match &svc["environment"] {
        Value::Mapping(_) => map_of(&svc["environment"]),
        Value::Sequence(seq) => seq
            .iter()
            .filter_map(s)
            .map(|kv| match kv.split_once('=') {
                Some((k, v)) => (k.to_string(), v.to_string()),
                None => (kv, String::new()),
            })
            .collect(),
        _ => BTreeMap::new(),
    };
    for (k, v) in &env {
        if v.replace("$$", "").contains('$') {
            errs.push(format!(
                "{origin}: {k} is interpolated ({v}): this check cannot see its value"
            ));
        }
    }
    let mut ports: Vec<u16> = strings(&svc["expose"])
        .iter()
        .filter_map(|p| p.parse().ok())
        .collect();
    for p in strings(&svc["ports"]) {
        // [ip:]host:container
        if let Some(container) = p.rsplit(':').next().and_then(|c| c.parse().ok()) {
            ports.push(container);
        }
    }
    let health = &svc["healthcheck"];
    let probes = if health["disable"].as_bool() == Some(true) {
        None
    } else {
        let argv = if health["test"].is_sequence() {
            let test = strings(&health["test"]);
            match test.first().map(String::as_str) {
                Some("CMD") => test[1..].to_vec(),
                _ => {
                    errs.push(format!(
                        "{origin}: healthcheck must be [\"CMD\", \"navi\", \"health\", ...]"
                    ));
                    return None;
                }
            }
        } else {
            image_healthcheck()
        };
        match health_probes(&argv, &env) {
            Ok(p) => Some(p),
            Err(e) => {
                errs.push(format!("{origin}: healthcheck: {e}"));
                Some(Vec::new())
            }
        }
    };
    Some(Container {
        origin,
        argv,
        env,
        ports,
        probes,
        ..Container::default()
    })
}

/// All of compose.yaml's checks; the errors found.
fn check_compose(compose: &Value) -> Vec<String> {
    let mut errs = Vec::new();
    let bins = workspace_bins();
    let services = compose["services"].as_mapping().expect("services");
    let mut ports: BTreeMap<String, BTreeSet<u16>> = infra_ports();
    let mut navi = BTreeSet::new();
    let mut broken = BTreeSet::new();
    let mut containers = Vec::new();
    for (name, svc) in services {
        let name = s(name).expect("service name");
        if let Some(c) = compose_container(&name, svc, &mut errs) {
            let before = errs.len();
            if let Some(sv) = check_container(&c, &bins, &mut errs) {
                ports.insert(name.clone(), sv.ports());
                navi.insert(name.clone());
            } else if let Some(m) = worker_metrics(&c) {
                ports.insert(name.clone(), BTreeSet::from([m]));
            } else {
                ports.remove(&name);
            }
            if errs.len() > before {
                broken.insert(name.clone());
            }
            containers.push((name, c));
        }
    }
    for (name, c) in &containers {
        let deps = &services[name.as_str()]["depends_on"];
        for (host, port) in container_endpoints(c) {
            let Some(known) = ports.get(&host) else {
                if services.contains_key(host.as_str()) && !broken.contains(&host) {
                    errs.push(format!("{}: {host} serves no port", c.origin));
                }
                continue;
            };
            if !known.contains(&port) {
                errs.push(format!(
                    "{}: uses {host}:{port}, but {host} listens on {known:?}",
                    c.origin
                ));
            }
            let dep = match deps {
                Value::Mapping(m) => m.get(host.as_str()).map(|d| s(&d["condition"])),
                Value::Sequence(seq) => seq
                    .iter()
                    .any(|d| s(d).as_deref() == Some(host.as_str()))
                    .then_some(None),
                _ => None,
            };
            let has_health =
                services[host.as_str()]["healthcheck"].is_mapping() || navi.contains(&host);
            match dep {
                None => errs.push(format!(
                    "{}: uses {host} but does not depend on it",
                    c.origin
                )),
                Some(cond) if has_health && cond.as_deref() != Some("service_healthy") => errs
                    .push(format!(
                        "{}: depends on {host} without condition: service_healthy",
                        c.origin
                    )),
                _ => {}
            }
        }
    }
    // The telemetry files point at the compose services.
    let mut infra = Vec::new();
    let collector = read("deploy/otel/collector.yaml");
    infra.extend(
        yaml_docs(&collector, "collector")
            .iter()
            .flat_map(|d| {
                let e = &d["exporters"]["otlp/jaeger"]["endpoint"];
                s(e).map(|v| endpoints(&v)).unwrap_or_default()
            })
            .map(|e| ("deploy/otel/collector.yaml", e)),
    );
    let prom = yaml("deploy/prometheus/prometheus.yml");
    for job in prom["scrape_configs"].as_sequence().into_iter().flatten() {
        for sc in job["static_configs"].as_sequence().into_iter().flatten() {
            for t in strings(&sc["targets"]) {
                infra.extend(
                    endpoints(&t)
                        .into_iter()
                        .map(|e| ("deploy/prometheus/prometheus.yml", e)),
                );
            }
        }
    }
    for (file, (host, port)) in infra {
        match ports.get(&host) {
            Some(known) if !known.contains(&port) => errs.push(format!(
                "{file}: uses {host}:{port}, but {host} listens on {known:?}"
            )),
            None if host != "127.0.0.1" => {
                errs.push(format!("{file}: {host} is not a compose service"))
            }
            _ => {}
        }
    }
    errs
}

#[test]
fn compose_services_match_the_binaries() {
    let compose = yaml("compose.yaml");
    let errs = check_compose(&compose);
    assert!(errs.is_empty(), "compose.yaml:\n  {}", errs.join("\n  "));
    // The one-shot sweep exists and drives the cluster.
    let sweep = strings(&compose["services"]["demo-sweep"]["command"]);
    assert_eq!(sweep.get(1).map(String::as_str), Some("sweep"));
    assert!(sweep.iter().any(|a| a == "--cluster"), "{sweep:?}");
}

/// The checker is only worth something if it fails: rename things in copies of
/// compose.yaml and see each one reported.
#[test]
fn checker_catches_renames() {
    let text = read("compose.yaml");
    let cases: &[(&str, &str, &str)] = &[
        // a misspelt variable of the service's own section
        ("NAVI_SIM_LISTEN:", "NAVI_SIM_LISTNE:", "NAVI_SIM_LISTNE"),
        // a variable of another service's section
        (
            "NAVI_PLACE_MAX_MESSAGE_BYTES:",
            "NAVI_SIM_MAX_MESSAGE_BYTES_X:",
            "NAVI_SIM_MAX_MESSAGE_BYTES_X",
        ),
        // a misspelt emulator variable (clap `env`)
        (
            "NAVI_EMULATOR_LATENCY_SCALE:",
            "NAVI_EMULATOR_LATENCY_SCLAE:",
            "NAVI_EMULATOR_LATENCY_SCLAE",
        ),
        // a renamed flag of `navi sweep`
        ("- \"--backbones\"", "- \"--backbone\"", "'--backbone'"),
        // a renamed subcommand
        (
            "[\"navi-sim\", \"serve\"]",
            "[\"navi-sim\", \"serv\"]",
            "`navi-sim serv` is refused",
        ),
        // a port changed on one side only
        ("- \"50064\"", "- \"50065\"", "50065"),
        (
            "http://perception:50052\"\n    expose",
            "http://perception:50053\"\n    expose",
            "perception:50053",
        ),
        // a health check at the wrong port
        (
            "\"health\", \"127.0.0.1:50054\"",
            "\"health\", \"127.0.0.1:50055\"",
            "50055",
        ),
    ];
    for (from, to, named) in cases {
        assert!(text.contains(from), "compose.yaml no longer has {from:?}");
        let altered = text.replacen(from, to, 1);
        let errs = check_compose(&yaml_docs(&altered, "altered compose")[0]);
        assert!(
            errs.iter().any(|e| e.contains(named)),
            "renaming {from:?} -> {to:?} went unnoticed: {errs:?}"
        );
    }
}

// ------------------------------------------------------------------------------------
// deploy/docker/Dockerfile

#[test]
fn image_builds_every_binary_with_its_libraries() {
    let docker = read("deploy/docker/Dockerfile");
    let arg = docker
        .lines()
        .find_map(|l| l.strip_prefix("ARG NAVI_BINARIES="))
        .expect("ARG NAVI_BINARIES");
    let listed: BTreeSet<String> = arg
        .trim_matches('"')
        .split_whitespace()
        .map(str::to_string)
        .collect();
    assert_eq!(listed, workspace_bins(), "NAVI_BINARIES of the Dockerfile");
    assert!(
        docker.contains("bash tools/dev.sh onnxruntime"),
        "the ONNX Runtime library comes from the same script as on a developer machine"
    );
    assert!(docker.contains("ENV ORT_DYLIB_PATH=/opt/onnxruntime/libonnxruntime.so"));
    // One runtime package per OpenCV module the workspace links.
    let cargo = read("Cargo.toml");
    let line = cargo
        .lines()
        .find(|l| l.starts_with("opencv = "))
        .expect("opencv dependency");
    let features = &line[line.find("features = [").expect("features") + 12..];
    let features = &features[..features.find(']').expect("]")];
    for module in features
        .split(',')
        .map(|f| f.trim().trim_matches('"'))
        .chain(["core"])
    {
        assert!(
            docker.contains(&format!("libopencv-{module}4")),
            "the runtime stage installs no libopencv-{module}*"
        );
    }
    let health = image_healthcheck();
    let cli = navi_cli::cli::Cli::try_parse_from_args(&health).expect("HEALTHCHECK parses");
    assert!(matches!(cli.command, navi_cli::cli::Command::Health(_)));
}

// ------------------------------------------------------------------------------------
// deploy/k8s

/// The objects of the base (its kustomization's resources) and the sweep Job template.
fn k8s_objects() -> Vec<(String, Value)> {
    let kust = yaml("deploy/k8s/base/kustomization.yaml");
    let mut files: Vec<String> = strings(&kust["resources"])
        .into_iter()
        .map(|f| format!("deploy/k8s/base/{f}"))
        .collect();
    files.push("deploy/k8s/jobs/sweep-job.yaml".into());
    files
        .into_iter()
        .flat_map(|f| {
            yaml_docs(&read(&f), &f)
                .into_iter()
                .map(move |d| (f.clone(), d))
        })
        .collect()
}

fn kind_name(d: &Value) -> (String, String) {
    (
        s(&d["kind"]).unwrap_or_default(),
        s(&d["metadata"]["name"]).unwrap_or_default(),
    )
}

/// A container's environment as the kubelet builds it: envFrom, then env (which wins).
fn k8s_env(
    c: &Value,
    config_maps: &BTreeMap<String, BTreeMap<String, String>>,
    secrets: &BTreeMap<String, BTreeMap<String, String>>,
    origin: &str,
    errs: &mut Vec<String>,
) -> BTreeMap<String, String> {
    let mut env = BTreeMap::new();
    for from in c["envFrom"].as_sequence().into_iter().flatten() {
        let (src, optional) = if from["configMapRef"].is_mapping() {
            let name = s(&from["configMapRef"]["name"]).unwrap_or_default();
            (config_maps.get(&name), false)
        } else {
            let name = s(&from["secretRef"]["name"]).unwrap_or_default();
            (
                secrets.get(&name),
                from["secretRef"]["optional"].as_bool() == Some(true),
            )
        };
        match src {
            Some(vars) => env.extend(vars.clone()),
            None if optional => {}
            None => errs.push(format!("{origin}: envFrom {from:?} names nothing")),
        }
    }
    for e in c["env"].as_sequence().into_iter().flatten() {
        let name = s(&e["name"]).unwrap_or_default();
        let value = if let Some(v) = s(&e["value"]) {
            Some(v)
        } else if e["valueFrom"]["secretKeyRef"].is_mapping() {
            let r = &e["valueFrom"]["secretKeyRef"];
            secrets
                .get(&s(&r["name"]).unwrap_or_default())
                .and_then(|m| m.get(&s(&r["key"]).unwrap_or_default()))
                .cloned()
        } else if e["valueFrom"]["configMapKeyRef"].is_mapping() {
            let r = &e["valueFrom"]["configMapKeyRef"];
            config_maps
                .get(&s(&r["name"]).unwrap_or_default())
                .and_then(|m| m.get(&s(&r["key"]).unwrap_or_default()))
                .cloned()
        } else if e["valueFrom"]["fieldRef"].is_mapping() {
            Some(format!("{name}-from-the-pod"))
        } else {
            None
        };
        match value {
            Some(v) => {
                env.insert(name, v);
            }
            None => errs.push(format!("{origin}: env {name} has no resolvable value")),
        }
    }
    env
}

/// `$(VAR)` in command and args, as Kubernetes expands them.
fn expand(arg: &str, env: &BTreeMap<String, String>) -> String {
    let mut out = String::new();
    let mut rest = arg;
    while let Some(i) = rest.find("$(") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        match after.find(')') {
            Some(j) if env.contains_key(&after[..j]) => {
                out.push_str(&env[&after[..j]]);
                rest = &after[j + 1..];
            }
            _ => {
                out.push_str("$(");
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

fn probe_of(p: &Value, names: &BTreeMap<String, u16>) -> Option<(Proto, u16)> {
    let port = |v: &Value| match v {
        Value::Number(n) => n.as_u64().and_then(|n| u16::try_from(n).ok()),
        Value::String(name) => names.get(name).copied(),
        _ => None,
    };
    if p["grpc"].is_mapping() {
        port(&p["grpc"]["port"]).map(|n| (Proto::Grpc, n))
    } else if p["httpGet"].is_mapping() {
        port(&p["httpGet"]["port"]).map(|n| (Proto::Http, n))
    } else {
        None
    }
}

fn labels(v: &Value) -> BTreeMap<String, String> {
    map_of(v)
}

fn selects(selector: &BTreeMap<String, String>, pod: &BTreeMap<String, String>) -> bool {
    selector.iter().all(|(k, v)| pod.get(k) == Some(v))
}

/// Does a NetworkPolicy admit pods labelled `from` to pods labelled `to` on `port`?
fn admitted(
    policies: &[Value],
    from: &BTreeMap<String, String>,
    to: &BTreeMap<String, String>,
    port: u16,
) -> bool {
    policies.iter().any(|np| {
        selects(&labels(&np["spec"]["podSelector"]["matchLabels"]), to)
            && np["spec"]["ingress"]
                .as_sequence()
                .into_iter()
                .flatten()
                .any(|rule| {
                    let ports_ok = match rule["ports"].as_sequence() {
                        None => true,
                        Some(ps) => ps
                            .iter()
                            .any(|p| p["port"].as_u64() == Some(u64::from(port))),
                    };
                    let from_ok = match rule["from"].as_sequence() {
                        None => true,
                        Some(peers) => peers.iter().any(|peer| {
                            peer["podSelector"].is_mapping()
                                && !peer["namespaceSelector"].is_mapping()
                                && selects(&labels(&peer["podSelector"]["matchLabels"]), from)
                        }),
                    };
                    ports_ok && from_ok
                })
    })
}

#[test]
fn kubernetes_base_matches_the_binaries() {
    let objects = k8s_objects();
    let mut errs = Vec::new();
    let bins = workspace_bins();
    let data = |d: &Value| {
        let mut m = map_of(&d["data"]);
        m.extend(map_of(&d["stringData"]));
        m
    };
    let mut config_maps = BTreeMap::new();
    let mut secrets = BTreeMap::new();
    let mut services = BTreeMap::new();
    let mut policies = Vec::new();
    for (_, d) in &objects {
        let (kind, name) = kind_name(d);
        match kind.as_str() {
            "ConfigMap" => {
                config_maps.insert(name, data(d));
            }
            "Secret" => {
                secrets.insert(name, data(d));
            }
            "Service" => {
                services.insert(name, d.clone());
            }
            "NetworkPolicy" => policies.push(d.clone()),
            _ => {}
        }
    }
    assert!(
        policies
            .iter()
            .any(|p| kind_name(p).1 == "default-deny-ingress"
                && labels(&p["spec"]["podSelector"]["matchLabels"]).is_empty()
                && p["spec"]["ingress"].is_null()),
        "a default-deny ingress policy"
    );
    // Every pod with a Navi container: (pod labels, container, serving).
    let mut pods = Vec::new();
    for (file, d) in &objects {
        let (kind, name) = kind_name(d);
        let template = match kind.as_str() {
            "Deployment" | "Job" => &d["spec"]["template"],
            _ => continue,
        };
        let pod_labels = labels(&template["metadata"]["labels"]);
        for c in template["spec"]["containers"]
            .as_sequence()
            .into_iter()
            .flatten()
        {
            if !s(&c["image"]).is_some_and(|i| i == "navi" || i.starts_with("navi:")) {
                continue;
            }
            let origin = format!("{file} {kind}/{name}");
            let env = k8s_env(c, &config_maps, &secrets, &origin, &mut errs);
            let argv: Vec<String> = strings(&c["command"])
                .into_iter()
                .chain(strings(&c["args"]))
                .map(|a| expand(&a, &env))
                .collect();
            let mut names = BTreeMap::new();
            let mut ports = Vec::new();
            for p in c["ports"].as_sequence().into_iter().flatten() {
                let n = p["containerPort"]
                    .as_u64()
                    .and_then(|n| u16::try_from(n).ok());
                if let Some(n) = n {
                    ports.push(n);
                    if let Some(pn) = s(&p["name"]) {
                        names.insert(pn, n);
                    }
                }
            }
            let probes: Vec<(Proto, u16)> = ["startupProbe", "readinessProbe", "livenessProbe"]
                .iter()
                .filter(|k| c[**k].is_mapping())
                .filter_map(|k| {
                    let p = probe_of(&c[*k], &names);
                    if p.is_none() {
                        errs.push(format!("{origin}: {k} is neither grpc nor httpGet"));
                    }
                    p
                })
                .collect();
            if !probes.is_empty() && !c["readinessProbe"].is_mapping() {
                errs.push(format!("{origin}: no readinessProbe"));
            }
            for k in ["requests", "limits"] {
                if !c["resources"][k]["cpu"].is_string() || !c["resources"][k]["memory"].is_string()
                {
                    errs.push(format!("{origin}: resources.{k} needs cpu and memory"));
                }
            }
            let container = Container {
                origin,
                argv,
                env,
                ports,
                port_names: names,
                probes: Some(probes),
            };
            let serving = check_container(&container, &bins, &mut errs);
            pods.push((pod_labels.clone(), container, serving));
        }
    }
    // Each Service targets the port its pods serve on.
    let mut service_ports: BTreeMap<(String, u16), (BTreeMap<String, String>, u16)> =
        BTreeMap::new();
    for (name, svc) in &services {
        let selector = labels(&svc["spec"]["selector"]);
        let Some((pod, c, Some(sv))) = pods.iter().find(|(l, _, _)| selects(&selector, l)) else {
            errs.push(format!("Service {name} selects no serving Navi pod"));
            continue;
        };
        for p in svc["spec"]["ports"].as_sequence().into_iter().flatten() {
            let port = p["port"]
                .as_u64()
                .and_then(|n| u16::try_from(n).ok())
                .unwrap_or(0);
            let target = match &p["targetPort"] {
                Value::Number(n) => n.as_u64().and_then(|n| u16::try_from(n).ok()),
                Value::String(pn) => c.port_names.get(pn).copied(),
                _ => Some(port),
            };
            if target != Some(sv.listen.port()) {
                errs.push(format!(
                    "Service {name}: port {port} targets {target:?}, the pods listen on {}",
                    sv.listen.port()
                ));
            }
            service_ports.insert((name.clone(), port), (pod.clone(), sv.listen.port()));
        }
    }
    // Every URL a container uses: a Service port, admitted by a NetworkPolicy.
    for (from, c, _) in &pods {
        for (host, port) in container_endpoints(c) {
            if !services.contains_key(&host) {
                // Postgres, Redis and the trace collector are outside the base.
                continue;
            }
            match service_ports.get(&(host.clone(), port)) {
                None => errs.push(format!(
                    "{}: uses {host}:{port}, which Service {host} does not serve",
                    c.origin
                )),
                Some((to, target)) => {
                    if !admitted(&policies, from, to, *target) {
                        errs.push(format!(
                            "{}: no NetworkPolicy admits it to {host}:{target}",
                            c.origin
                        ));
                    }
                }
            }
        }
    }
    // The inner services admit nobody but the orchestrator and each other's callers.
    for (to, c, serving) in &pods {
        let Some(sv) = serving else { continue };
        let stranger =
            BTreeMap::from([("app.kubernetes.io/name".to_string(), "stranger".to_string())]);
        if admitted(&policies, &stranger, to, sv.listen.port()) {
            errs.push(format!("{}: any pod may reach it", c.origin));
        }
    }
    assert!(errs.is_empty(), "deploy/k8s:\n  {}", errs.join("\n  "));
    assert!(
        pods.iter().any(
            |(l, c, _)| l.get("navi.dev/orchestrator").map(String::as_str) == Some("true")
                && c.argv.get(1).map(String::as_str) == Some("worker")
        ),
        "a navi worker Deployment"
    );
}

/// Overlays change sizes, not commands: the checks above cover what runs.
#[test]
fn kubernetes_overlays_change_no_command_or_variable_but_globals() {
    let mut errs = Vec::new();
    for overlay in ["dev", "scale"] {
        let dir = format!("deploy/k8s/overlays/{overlay}");
        let kust = yaml(&format!("{dir}/kustomization.yaml"));
        let mut files: Vec<String> = strings(&kust["resources"])
            .into_iter()
            .filter(|r| !r.starts_with(".."))
            .collect();
        for p in kust["patches"].as_sequence().into_iter().flatten() {
            if let Some(path) = s(&p["path"]) {
                files.push(path);
            }
            if let Some(inline) = s(&p["patch"]) {
                for op in yaml_docs(&inline, "inline patch")
                    .iter()
                    .flat_map(|d| d.as_sequence().cloned().unwrap_or_default())
                {
                    let path = s(&op["path"]).unwrap_or_default();
                    if ["/command", "/args", "/env"]
                        .iter()
                        .any(|k| path.contains(k))
                    {
                        errs.push(format!("{dir}: a patch changes {path}"));
                    }
                }
            }
        }
        for f in files {
            let rel = format!("{dir}/{f}");
            for d in yaml_docs(&read(&rel), &rel) {
                let (kind, name) = kind_name(&d);
                if kind == "ConfigMap" && name == "navi-env" {
                    let vars = map_of(&d["data"]);
                    let src = EnvSource::from_pairs(vars.clone());
                    if let Err(e) = src.check_scope(&[]) {
                        errs.push(format!("{rel}: {e} (navi-env reaches every container)"));
                    }
                    if let Err(e) = GlobalConfig::from_source(&src) {
                        errs.push(format!("{rel}: {e}"));
                    }
                }
                let containers = &d["spec"]["template"]["spec"]["containers"];
                for c in containers.as_sequence().into_iter().flatten() {
                    if s(&c["image"]).is_some_and(|i| i == "navi" || i.starts_with("navi:")) {
                        errs.push(format!("{rel}: {kind}/{name} redefines a Navi container"));
                    }
                }
            }
        }
    }
    assert!(errs.is_empty(), "overlays:\n  {}", errs.join("\n  "));
}

/// KEDA's query runs on the real schema (a freshly migrated database) and counts the
/// jobs that still need a worker: queued and running, not finished.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keda_query_counts_the_jobs_that_need_a_worker() {
    let keda = yaml_docs(&read("deploy/k8s/base/keda.yaml"), "keda.yaml");
    let so = keda
        .iter()
        .find(|d| kind_name(d).0 == "ScaledObject")
        .expect("ScaledObject");
    let trigger = &so["spec"]["triggers"][0];
    assert_eq!(s(&trigger["type"]).as_deref(), Some("postgresql"));
    let query = s(&trigger["metadata"]["query"]).expect("query");
    let db = navi_store::TestDatabase::create(&navi_store::test_admin_url())
        .await
        .expect("test database (Postgres at NAVI_TEST_DATABASE_URL)");
    let count = |pool: sqlx::PgPool, q: String| async move {
        sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(q))
            .fetch_one(&pool)
            .await
            .expect("KEDA's query runs")
    };
    assert_eq!(count(db.pool.clone(), query.clone()).await, 0);
    let store = navi_store::open(&db.url()).await.expect("store");
    let jobs = (0..3)
        .map(|i| navi_store::JobSpec {
            split: "val_unseen".into(),
            episode_id: i.to_string(),
            backbone: "navi-rules".into(),
            config_label: "hops=1".into(),
            config: serde_json::json!({"hops": 1}),
        })
        .collect();
    let sweep = store
        .create_sweep(&navi_store::SweepSpec {
            label: "keda".into(),
            config: serde_json::json!({}),
            max_attempts: 1,
            jobs,
        })
        .await
        .expect("sweep");
    assert_eq!(count(db.pool.clone(), query.clone()).await, 3, "3 queued");
    let claim = store
        .claim(sweep, "w", std::time::Duration::from_secs(60))
        .await
        .expect("claim")
        .expect("a job");
    assert_eq!(
        count(db.pool.clone(), query.clone()).await,
        3,
        "2 queued + 1 running"
    );
    store
        .release(&claim.lease, "gave up")
        .await
        .expect("release");
    // max_attempts 1: released on its last attempt, the job is failed (finished).
    assert_eq!(
        count(db.pool.clone(), query.clone()).await,
        2,
        "a failed job is done"
    );
    drop(store);
    db.drop_database().await.expect("drop");
}

/// navi-rules hands every view reasoning accepted to perception: a view reasoning
/// accepts and perception refuses would fail deep inside a call instead of at the
/// edge, so the two services' image limits are the same.
#[test]
fn reasoning_accepts_no_larger_image_than_perception() {
    let perception = navi_perception::PerceptionConfig::default().image_limits;
    assert_eq!(navi_reasoning::service::IMAGE_LIMITS, perception);
}
