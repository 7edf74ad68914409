//! Where the Rerun stream goes besides `run.rrd`: the `--rerun` modes, viewer URLs (parsed by
//! rerun's own URI type when the flag is read), and finding or starting a local viewer bound to
//! 127.0.0.1.

use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use rerun::external::re_uri::ProxyUri;

/// The viewer's default gRPC port (`rerun` listens there).
pub const DEFAULT_PORT: u16 = 9876;

/// Where the stream goes besides `run.rrd`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunMode {
    /// Only the run directory's `run.rrd`.
    Save,
    /// Also stream to the viewer at this `rerun+http://HOST:PORT/proxy` URL.
    Connect(ProxyUri),
    /// Start a viewer (the `rerun` binary on PATH, bound to 127.0.0.1) and stream to it.
    Spawn,
    /// No Rerun recording at all.
    Off,
}

impl FromStr for RerunMode {
    type Err = String;

    /// `save`, `spawn`, `off`, `connect` (the local default viewer) or `connect=URL`, where
    /// URL is `HOST:PORT`, `http://HOST:PORT` or `rerun+http://HOST:PORT/proxy`.
    fn from_str(s: &str) -> Result<Self, String> {
        let usage = format!(
            "use save, spawn, connect, connect=URL (e.g. connect=rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy) or off"
        );
        match s {
            "save" => Ok(Self::Save),
            "spawn" => Ok(Self::Spawn),
            "off" | "none" => Ok(Self::Off),
            "connect" => Ok(Self::Connect(default_uri())),
            _ => match s.strip_prefix("connect=") {
                Some(url) if !url.is_empty() => {
                    let full = with_scheme(url);
                    ProxyUri::from_str(&full)
                        .map(Self::Connect)
                        .map_err(|e| format!("invalid Rerun URL '{url}' ({e}): expected rerun+http://HOST:PORT/proxy"))
                }
                _ => Err(format!("unknown --rerun mode '{s}': {usage}")),
            },
        }
    }
}

fn default_uri() -> ProxyUri {
    ProxyUri::from_str(&format!("rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy")).expect("a valid built-in URL")
}

/// The short forms `HOST:PORT` and `http://HOST:PORT` as a full proxy URL.
fn with_scheme(url: &str) -> String {
    let url = url.trim_end_matches('/');
    if url.starts_with("rerun") {
        return url.to_owned();
    }
    format!("rerun+http://{}/proxy", url.trim_start_matches("http://"))
}

/// Whether a viewer answers at `uri` (a TCP connect within 0.8 s).
fn reachable(uri: &ProxyUri) -> bool {
    let addr: Option<SocketAddr> = (uri.origin.format_host().as_str(), uri.origin.port)
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next());
    addr.is_some_and(|a| TcpStream::connect_timeout(&a, Duration::from_millis(800)).is_ok())
}

/// The `rerun` viewer binary: on PATH, else the one `scripts/bootstrap.sh --rerun` installs.
fn viewer_binary() -> Option<PathBuf> {
    which::which("rerun").ok().or_else(|| {
        let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/rerun-venv/bin/rerun");
        venv.is_file().then_some(venv)
    })
}

/// Starts the `rerun` viewer on 127.0.0.1 (or finds one running); its URL, or why not.
fn spawn_viewer() -> Result<ProxyUri, String> {
    let uri = default_uri();
    if reachable(&uri) {
        return Ok(uri);
    }
    let exe = viewer_binary().ok_or_else(|| {
        "no `rerun` binary on PATH (scripts/bootstrap.sh --rerun, or pip install rerun-sdk==0.36.3)".to_owned()
    })?;
    let opts = rerun::SpawnOptions {
        port: DEFAULT_PORT,
        executable_path: Some(exe.display().to_string()),
        extra_args: vec!["--bind".into(), "127.0.0.1".into()],
        ..Default::default()
    };
    rerun::spawn(&opts).map_err(|e| e.to_string())?;
    if reachable(&uri) {
        Ok(uri)
    } else {
        Err("the viewer did not start listening (no display?)".into())
    }
}

/// The viewer to stream to for `mode`, or `None` (saying why on stderr) when there is none:
/// a missing viewer never stops training, the run still records to `rrd`.
pub(super) fn stream_target(mode: &RerunMode, rrd: &Path) -> Option<ProxyUri> {
    let why = match mode {
        RerunMode::Off | RerunMode::Save => return None,
        RerunMode::Connect(uri) if reachable(uri) => return Some(uri.clone()),
        RerunMode::Connect(uri) => format!("no viewer reachable at {uri}"),
        RerunMode::Spawn => match spawn_viewer() {
            Ok(uri) => return Some(uri),
            Err(why) => format!("could not start a viewer ({why})"),
        },
    };
    eprintln!("rerun: {why}; training goes on, recording to {} only", rrd.display());
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_and_urls_parse_or_say_what_is_expected() {
        assert_eq!("save".parse::<RerunMode>(), Ok(RerunMode::Save));
        assert_eq!("connect".parse::<RerunMode>(), Ok(RerunMode::Connect(default_uri())));
        let short = "connect=127.0.0.1:9000".parse::<RerunMode>().unwrap();
        let full = "connect=rerun+http://127.0.0.1:9000/proxy"
            .parse::<RerunMode>()
            .unwrap();
        assert_eq!(short, full);
        let RerunMode::Connect(uri) = full else {
            panic!("connect mode")
        };
        assert_eq!(uri.origin.port, 9000);
        let err = "connect=rerun+http://".parse::<RerunMode>().unwrap_err();
        assert!(err.contains("invalid Rerun URL"), "{err}");
        let err = "stream".parse::<RerunMode>().unwrap_err();
        assert!(err.contains("unknown --rerun mode 'stream'"), "{err}");
    }
}
