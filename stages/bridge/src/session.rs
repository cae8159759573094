//! The Zenoh session: its configuration from the command line (and an optional Zenoh JSON5
//! file), checked before anything is opened so a typo fails at start with the reason.
//!
//! Defaults are for one machine, like acquire's UDP socket: peer mode, listening on
//! `tcp/127.0.0.1:7447` only, multicast scouting off (it would announce the bridge to the
//! whole LAN on 224.0.0.224:7446). Anything else is named explicitly: `--listen` on another
//! interface (with a warning), `--connect` to a router or to peers, `--multicast-scouting`.
//! With `--zenoh-config FILE` the file decides everything the flags leave unset.

use anyhow::{Context, Result, bail};
use std::net::IpAddr;
use std::path::PathBuf;
use std::str::FromStr;
use zenoh::config::EndPoint;

/// The default listening endpoint: loopback, Zenoh's usual port.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Transports this build has (the `zenoh` crate's `transport_*` features in Cargo.toml).
const PROTOCOLS: &[&str] = &["tcp"];

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Talks to other peers directly and listens for them (default).
    Peer,
    /// Connects to a Zenoh router (`--connect`); listens on nothing.
    Client,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct ZenohArgs {
    /// Zenoh mode [default: peer, or the config file's].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoint to listen on, repeatable [default: tcp/127.0.0.1:7447, loopback only].
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a router or peer to connect to, repeatable (e.g. tcp/192.168.1.10:7447).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Find peers and routers by UDP multicast on the LAN (off by default).
    #[arg(long, conflicts_with = "no_multicast_scouting")]
    pub multicast_scouting: bool,
    /// Turn multicast scouting off even when the --zenoh-config file turns it on.
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file for anything else (access control, timeouts,
    /// ...); the flags above override it.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// A checked configuration and what it says, for the ready line and the status samples.
pub struct Built {
    pub config: zenoh::Config,
    pub mode: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// Non-loopback listening endpoints (warned about at start).
    pub exposed: Vec<String>,
}

/// Parses an endpoint and refuses what this build cannot use, naming the option.
pub fn check_endpoint(option: &str, s: &str) -> Result<EndPoint> {
    let ep = EndPoint::from_str(s).map_err(|e| {
        anyhow::anyhow!("{option} '{s}': not a Zenoh endpoint ({e}); write e.g. tcp/127.0.0.1:7447")
    })?;
    let proto = ep.protocol().as_str().to_string();
    if !PROTOCOLS.contains(&proto.as_str()) {
        bail!(
            "{option} '{s}': protocol '{proto}' is not built into evgest-bridge (it has: {}); \
             write e.g. tcp/127.0.0.1:7447",
            PROTOCOLS.join(", ")
        );
    }
    let address = ep.address().as_str().to_string();
    let Some((host, port)) = address.rsplit_once(':') else {
        bail!("{option} '{s}': no port; write e.g. tcp/127.0.0.1:7447");
    };
    if port.parse::<u16>().is_err() {
        bail!("{option} '{s}': port '{port}' is not a number from 0 to 65535");
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        bail!("{option} '{s}': no host; write e.g. tcp/127.0.0.1:7447");
    }
    Ok(ep)
}

/// Does a listening endpoint bind only loopback? (`localhost`, 127.0.0.0/8, ::1)
pub fn is_loopback(ep: &EndPoint) -> bool {
    let address = ep.address().as_str().to_string();
    let host = address
        .rsplit_once(':')
        .map(|(h, _)| h)
        .unwrap_or(&address)
        .trim_start_matches('[')
        .trim_end_matches(']');
    host == "localhost" || IpAddr::from_str(host).is_ok_and(|ip| ip.is_loopback())
}

/// The string values in a JSON value (endpoint lists may be mode-dependent objects).
fn strings(v: &serde_json::Value, out: &mut Vec<String>) {
    match v {
        serde_json::Value::String(s) => out.push(s.clone()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| strings(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| strings(x, out)),
        _ => {}
    }
}

fn get_strings(config: &zenoh::Config, key: &str) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(json) = config.get_json(key)
        && let Ok(v) = serde_json::from_str::<serde_json::Value>(&json)
    {
        strings(&v, &mut out);
    }
    out
}

/// Zenoh's error, kept as the source of a message that says what the bridge was doing.
pub fn zenoh_error(e: zenoh::Error) -> anyhow::Error {
    anyhow::Error::from_boxed(e)
}

fn insert(config: &mut zenoh::Config, key: &str, value: serde_json::Value) -> Result<()> {
    config
        .insert_json5(key, &value.to_string())
        .map_err(zenoh_error)
        .with_context(|| format!("Zenoh config '{key}' = {value}"))
}

/// Builds the session configuration.
pub fn build(args: &ZenohArgs) -> Result<Built> {
    let listen: Vec<EndPoint> = args
        .listen
        .iter()
        .map(|s| check_endpoint("--listen", s))
        .collect::<Result<_>>()?;
    let connect: Vec<EndPoint> = args
        .connect
        .iter()
        .map(|s| check_endpoint("--connect", s))
        .collect::<Result<_>>()?;
    let mut config = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(zenoh_error)
            .with_context(|| format!("--zenoh-config {}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let from_file = args.zenoh_config.is_some();
    if let Some(mode) = args.mode {
        insert(&mut config, "mode", mode.as_str().into())?;
    } else if !from_file {
        insert(&mut config, "mode", "peer".into())?;
    }
    let mode = config
        .get_json("mode")
        .ok()
        .and_then(|j| serde_json::from_str::<String>(&j).ok())
        .unwrap_or_else(|| "peer".into());
    if mode == "client" && !listen.is_empty() {
        bail!("--listen: a Zenoh client listens on nothing; use --mode peer to listen");
    }
    let as_json =
        |eps: &[EndPoint]| serde_json::json!(eps.iter().map(|e| e.to_string()).collect::<Vec<_>>());
    if !listen.is_empty() {
        insert(&mut config, "listen/endpoints", as_json(&listen))?;
    } else if !from_file && mode != "client" {
        insert(
            &mut config,
            "listen/endpoints",
            serde_json::json!([DEFAULT_LISTEN]),
        )?;
    }
    if !connect.is_empty() {
        insert(&mut config, "connect/endpoints", as_json(&connect))?;
    }
    if args.multicast_scouting {
        insert(&mut config, "scouting/multicast/enabled", true.into())?;
    } else if args.no_multicast_scouting || !from_file {
        insert(&mut config, "scouting/multicast/enabled", false.into())?;
    }
    let multicast_scouting = config
        .get_json("scouting/multicast/enabled")
        .ok()
        .and_then(|j| serde_json::from_str::<bool>(&j).ok())
        .unwrap_or(true);
    let connect = get_strings(&config, "connect/endpoints");
    if mode == "client" && connect.is_empty() && !multicast_scouting {
        bail!(
            "--mode client needs a router to connect to: --connect tcp/HOST:7447 \
             (or --multicast-scouting to find one on the LAN)"
        );
    }
    // In client mode Zenoh ignores the listen endpoints (a mode-dependent default may list some).
    let listen = if mode == "client" {
        Vec::new()
    } else {
        get_strings(&config, "listen/endpoints")
    };
    let exposed = listen
        .iter()
        .filter(|s| EndPoint::from_str(s).map_or(true, |ep| !is_loopback(&ep)))
        .cloned()
        .collect();
    Ok(Built {
        config,
        mode,
        listen,
        connect,
        multicast_scouting,
        exposed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(listen: &[&str], connect: &[&str]) -> ZenohArgs {
        ZenohArgs {
            mode: None,
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            multicast_scouting: false,
            no_multicast_scouting: false,
            zenoh_config: None,
        }
    }

    #[test]
    fn defaults_are_loopback_peer_without_multicast() {
        let b = build(&args(&[], &[])).unwrap();
        assert_eq!(b.mode, "peer");
        assert_eq!(b.listen, vec![DEFAULT_LISTEN.to_string()]);
        assert!(b.connect.is_empty());
        assert!(!b.multicast_scouting);
        assert!(b.exposed.is_empty());
    }

    #[test]
    fn flags_are_applied_and_exposure_is_seen() {
        let b = build(&args(
            &["tcp/0.0.0.0:7447", "tcp/[::1]:7448", "tcp/localhost:7449"],
            &["tcp/192.168.1.10:7447"],
        ))
        .unwrap();
        assert_eq!(b.listen.len(), 3);
        assert_eq!(b.exposed, vec!["tcp/0.0.0.0:7447".to_string()]);
        assert_eq!(b.connect, vec!["tcp/192.168.1.10:7447".to_string()]);
    }

    #[test]
    fn bad_endpoints_are_refused_with_the_reason() {
        for (ep, why) in [
            ("127.0.0.1:7447", "not a Zenoh endpoint"),
            ("udp/127.0.0.1:7447", "protocol 'udp' is not built"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/127.0.0.1:99999", "not a number"),
            ("tcp/:7447", "no host"),
        ] {
            let e = build(&args(&[ep], &[])).err().unwrap().to_string();
            assert!(e.contains("--listen") && e.contains(why), "{ep}: {e}");
        }
        let e = build(&args(&[], &["nonsense"])).err().unwrap().to_string();
        assert!(e.contains("--connect 'nonsense'"), "{e}");
    }

    #[test]
    fn client_mode_needs_a_router() {
        let mut a = args(&[], &[]);
        a.mode = Some(Mode::Client);
        let e = build(&a).err().unwrap().to_string();
        assert!(e.contains("--connect"), "{e}");
        a.connect = vec!["tcp/127.0.0.1:7447".into()];
        let b = build(&a).unwrap();
        assert_eq!(b.mode, "client");
        assert!(b.listen.is_empty());
        a.listen = vec!["tcp/127.0.0.1:7448".into()];
        assert!(build(&a).is_err());
    }

    #[test]
    fn a_config_file_is_read_and_flags_override_it() {
        let dir = std::env::temp_dir().join(format!("evgest-bridge-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("zenoh.json5");
        std::fs::write(
            &path,
            "{ mode: 'peer', listen: { endpoints: ['tcp/127.0.0.1:7550'] },\n  // a comment\n  scouting: { multicast: { enabled: true } } }",
        )
        .unwrap();
        let mut a = args(&[], &[]);
        a.zenoh_config = Some(path.clone());
        let b = build(&a).unwrap();
        assert_eq!(b.listen, vec!["tcp/127.0.0.1:7550".to_string()]);
        assert!(b.multicast_scouting);
        a.no_multicast_scouting = true;
        a.listen = vec!["tcp/127.0.0.1:7551".into()];
        let b = build(&a).unwrap();
        assert_eq!(b.listen, vec!["tcp/127.0.0.1:7551".to_string()]);
        assert!(!b.multicast_scouting);
        std::fs::write(&path, "{ mode: 'peer', nonsense_key: 1 }").unwrap();
        a.listen.clear();
        let e = format!("{:#}", build(&a).err().unwrap());
        assert!(e.contains("--zenoh-config"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
