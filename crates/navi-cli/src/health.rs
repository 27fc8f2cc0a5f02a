//! `navi health`: the health check of the containers. Asks `grpc.health.v1.Health/
//! Check` at each address (the runner of every service serves it), or with `--http`
//! GETs `/healthz` (the VLM emulator). Without an address it checks the listen
//! address of every service configured in its environment (`NAVI_<SECTION>_LISTEN`,
//! the emulator's over HTTP), so that one HEALTHCHECK in the image fits every service
//! container. It never changes anything.

use anyhow::{Context, bail};
use navi_service::config::SECTIONS;
use navi_service::{EnvSource, ServerConfig};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

#[derive(clap::Args, Debug, Clone)]
pub struct HealthArgs {
    /// Addresses to check (`host:port` or `http://host:port`); default: every
    /// `NAVI_<SECTION>_LISTEN` of the environment.
    pub addrs: Vec<String>,
    /// Check over HTTP (GET /healthz answers 200) instead of gRPC health.
    #[arg(long)]
    pub http: bool,
    /// The gRPC service to ask about (empty: the server as a whole).
    #[arg(long, default_value = "")]
    pub service: String,
    /// Time allowed for each check, connection included.
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
}

/// One check to make.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Probe {
    /// gRPC health at this URI (`http://host:port`).
    Grpc(String),
    /// HTTP GET /healthz at `host:port`.
    Http(String),
}

fn strip_scheme(addr: &str) -> &str {
    addr.strip_prefix("http://").unwrap_or(addr)
}

/// A listen address as a client reaches it from inside the same host or container:
/// the unspecified address becomes loopback.
fn local(addr: SocketAddr) -> SocketAddr {
    match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), addr.port())
        }
        IpAddr::V6(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V6(Ipv6Addr::LOCALHOST), addr.port())
        }
        _ => addr,
    }
}

/// What to check: the given addresses, else the services configured in `env`.
pub fn probes(args: &HealthArgs, env: &EnvSource) -> anyhow::Result<Vec<Probe>> {
    if !args.addrs.is_empty() {
        return Ok(args
            .addrs
            .iter()
            .map(|a| {
                let hostport = strip_scheme(a).trim_end_matches('/').to_string();
                if args.http {
                    Probe::Http(hostport)
                } else {
                    Probe::Grpc(format!("http://{hostport}"))
                }
            })
            .collect());
    }
    let mut out = Vec::new();
    for section in SECTIONS {
        let var = format!("NAVI_{section}_LISTEN");
        if env.get(&var).is_none_or(|v| v.trim().is_empty()) {
            continue;
        }
        // Read the address with the same parser as the service.
        let s = env.section(section);
        let listen = if section == "EMULATOR" {
            s.require::<SocketAddr>("LISTEN")?
        } else {
            ServerConfig::from_section(&s, 0)?.listen
        };
        let addr = local(listen);
        out.push(if section == "EMULATOR" || args.http {
            Probe::Http(addr.to_string())
        } else {
            Probe::Grpc(format!("http://{addr}"))
        });
    }
    if out.is_empty() {
        bail!("no address given and no NAVI_<SECTION>_LISTEN in the environment");
    }
    Ok(out)
}

async fn grpc(uri: &str, service: &str) -> anyhow::Result<()> {
    use tonic_health::pb::HealthCheckRequest;
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::health_client::HealthClient;
    let channel = navi_service::runner::endpoint(uri)?
        .connect()
        .await
        .with_context(|| format!("connecting to {uri}"))?;
    let status = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: service.to_string(),
        })
        .await
        .with_context(|| format!("health check of {uri}"))?
        .into_inner()
        .status();
    if status != ServingStatus::Serving {
        bail!("{uri} is {}", status.as_str_name());
    }
    Ok(())
}

async fn http(hostport: &str) -> anyhow::Result<()> {
    let mut stream = tokio::net::TcpStream::connect(hostport)
        .await
        .with_context(|| format!("connecting to {hostport}"))?;
    let request = format!("GET /healthz HTTP/1.1\r\nHost: {hostport}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).await?;
    // The status line is all that is read (bounded).
    let mut head = [0u8; 64];
    let mut n = 0;
    while n < head.len() && !head[..n].contains(&b'\n') {
        let read = stream.read(&mut head[n..]).await?;
        if read == 0 {
            break;
        }
        n += read;
    }
    let line = String::from_utf8_lossy(&head[..n]);
    let code = line.split_whitespace().nth(1).unwrap_or("");
    if !line.starts_with("HTTP/") || code != "200" {
        bail!(
            "http://{hostport}/healthz answered {:?}",
            line.lines().next().unwrap_or("")
        );
    }
    Ok(())
}

/// Runs one probe within `timeout`.
pub async fn check(probe: &Probe, service: &str, timeout: Duration) -> anyhow::Result<()> {
    let run = async {
        match probe {
            Probe::Grpc(uri) => grpc(uri, service).await,
            Probe::Http(hostport) => http(hostport).await,
        }
    };
    match tokio::time::timeout(timeout, run).await {
        Ok(r) => r,
        Err(_) => bail!("{probe:?}: no answer within {timeout:?}"),
    }
}

/// `navi health`: every probe must pass.
pub async fn run(args: HealthArgs) -> anyhow::Result<()> {
    let env = EnvSource::from_process()?;
    let timeout = Duration::from_millis(args.timeout_ms.max(1));
    for probe in probes(&args, &env)? {
        check(&probe, &args.service, timeout).await?;
        match &probe {
            Probe::Grpc(uri) => println!("{uri} SERVING"),
            Probe::Http(hostport) => println!("http://{hostport}/healthz ok"),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(addrs: &[&str], http: bool) -> HealthArgs {
        HealthArgs {
            addrs: addrs.iter().map(|s| s.to_string()).collect(),
            http,
            service: String::new(),
            timeout_ms: 100,
        }
    }

    #[test]
    fn probes_from_arguments_and_from_the_environment() {
        let none = EnvSource::from_pairs(Vec::<(String, String)>::new());
        assert_eq!(
            probes(&args(&["sim:50061", "http://place:50064/"], false), &none).expect("ok"),
            vec![
                Probe::Grpc("http://sim:50061".into()),
                Probe::Grpc("http://place:50064".into())
            ]
        );
        assert_eq!(
            probes(&args(&["http://emu:8088"], true), &none).expect("ok"),
            vec![Probe::Http("emu:8088".into())]
        );
        assert!(probes(&args(&[], false), &none).is_err());
        let env = EnvSource::from_pairs([
            ("NAVI_SIM_LISTEN", "0.0.0.0:50061"),
            ("NAVI_EMULATOR_LISTEN", "0.0.0.0:8088"),
        ]);
        assert_eq!(
            probes(&args(&[], false), &env).expect("ok"),
            vec![
                Probe::Grpc("http://127.0.0.1:50061".into()),
                Probe::Http("127.0.0.1:8088".into())
            ]
        );
        let bad = EnvSource::from_pairs([("NAVI_SIM_LISTEN", "nowhere")]);
        let err = probes(&args(&[], false), &bad).expect_err("malformed");
        assert!(err.to_string().contains("NAVI_SIM_LISTEN"), "{err}");
    }
}
