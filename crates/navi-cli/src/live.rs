//! A live progress line on a terminal's stderr while a long command runs: redrawn in
//! place every second, left on screen at the end; nothing when stderr is not a
//! terminal or the command answers in JSON.

use std::future::Future;
use std::time::Duration;

/// Whether a command draws its progress line.
pub fn wanted(json: bool) -> bool {
    !json && std::io::IsTerminal::is_terminal(&std::io::stderr())
}

/// Awaits `work`, drawing what `line` gives (`None`: nothing new this tick) every
/// second when `live`.
pub async fn drawn<T, L, F>(work: impl Future<Output = T>, live: bool, mut line: L) -> T
where
    L: FnMut() -> F,
    F: Future<Output = Option<String>>,
{
    tokio::pin!(work);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let out = loop {
        tokio::select! {
            r = &mut work => break r,
            _ = tick.tick(), if live => {
                if let Some(l) = line().await {
                    eprint!("\r\x1b[2K{l}");
                }
            }
        }
    };
    if live && let Some(l) = line().await {
        eprintln!("\r\x1b[2K{l}");
    }
    out
}
