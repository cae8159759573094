//! The Zenoh session: its configuration from the command line (and an optional Zenoh JSON5
//! file), checked before anything is opened so a typo fails at start with the reason.
//!
//! Defaults are for one machine, like acquire's UDP socket: peer mode, listening on
//! `tcp/127.0.0.1:7447` only, multicast scouting off (it would announce the bridge to the
//! whole LAN on 224.0.0.224:7446), access control on ([`crate::access`]). With `--ros2` the
//! default is what ROS 2 users run: a client of the `rmw_zenohd` router at
//! `tcp/127.0.0.1:7447`, binding no port. Anything else is named explicitly: `--listen`,
//! `--connect`, `--mode`, `--multicast-scouting`.
//!
//! Beyond loopback a listener must authenticate who connects: TLS with client certificates
//! (`--tls-certificate`, `--tls-private-key`, `--tls-root-ca`; a `tls/` endpoint) or Zenoh's
//! user/password (`--zenoh-users`); else the bridge refuses to start, saying what to set
//! (`--allow-plain-network` for an isolated lab network). With `--zenoh-config FILE` the
//! file decides everything the flags leave unset (its own `access_control` included).

use anyhow::{Context, Result, bail};
use std::net::IpAddr;
use std::path::PathBuf;
use std::str::FromStr;
use zenoh::config::EndPoint;

/// The default listening endpoint: loopback, Zenoh's usual port.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Transports this build has (the `zenoh` crate's `transport_*` features in Cargo.toml).
const PROTOCOLS: &[&str] = &["tcp", "tls"];

/// Where ROS 2's router listens (rmw_zenoh's default router configuration), and where a
/// bridge with `--ros2` connects by default.
pub const ROS2_ROUTER: &str = "tcp/127.0.0.1:7447";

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
    /// TLS: this bridge's certificate (PEM), presented to whoever connects to its `tls/`
    /// endpoints and to the routers it connects to (`evgest certs` makes one).
    #[arg(long, value_name = "FILE", requires = "tls_private_key")]
    pub tls_certificate: Option<PathBuf>,
    /// TLS: the private key of --tls-certificate (PEM, owner-only).
    #[arg(long, value_name = "FILE", requires = "tls_certificate")]
    pub tls_private_key: Option<PathBuf>,
    /// TLS: the authority (PEM) whose certificates this bridge trusts: robot controllers'
    /// client certificates, and routers' when connecting.
    #[arg(long, value_name = "FILE")]
    pub tls_root_ca: Option<PathBuf>,
    /// TLS without client certificates: anyone may connect to the `tls/` endpoints (then
    /// authenticate them with --zenoh-users).
    #[arg(long)]
    pub tls_no_client_auth: bool,
    /// Zenoh user/password authentication of whoever connects: a file of `user:password`
    /// lines (owner-only).
    #[arg(long, value_name = "FILE")]
    pub zenoh_users: Option<PathBuf>,
    /// The `user:password` this bridge gives the router it connects to (a file of one line,
    /// owner-only).
    #[arg(long, value_name = "FILE")]
    pub zenoh_credentials: Option<PathBuf>,
    /// Turn access control off: any remote may put on the cell's keys, and robots would
    /// act on what it says. For tests of a cell on one machine only.
    #[arg(long)]
    pub no_access_control: bool,
    /// Listen beyond loopback without authenticating who connects (an isolated lab
    /// network): anyone who reaches the port receives the classifications.
    #[arg(long)]
    pub allow_plain_network: bool,
}

/// What the access control and ROS 2 defaults need to know of the bridge.
pub struct Scope {
    /// `<prefix>/<cell>`: the keys the bridge speaks for.
    pub cell_keys: String,
    /// The ROS 2 domain with `--ros2`.
    pub ros_domain: Option<u32>,
}

/// A checked configuration and what it says, for the ready line and the status samples.
pub struct Built {
    pub config: zenoh::Config,
    pub mode: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// What the session's security is, in words (the ready line).
    pub security: String,
    /// Lines to say at start (exposure without encryption).
    pub warnings: Vec<String>,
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

/// A file of secrets must be readable by its owner alone.
fn check_private(option: &str, path: &std::path::Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).with_context(|| format!("{option} {}", path.display()))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        bail!(
            "{option} {}: readable by others (mode {mode:o}); it holds secrets: chmod 600 it",
            path.display()
        );
    }
    Ok(())
}

fn check_readable(option: &str, path: &std::path::Path) -> Result<String> {
    if !path.is_file() {
        bail!("{option} {}: no such file", path.display());
    }
    Ok(path.display().to_string())
}

/// Builds the session configuration.
pub fn build(args: &ZenohArgs, cx: &Scope) -> Result<Built> {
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
    // ROS 2 users run a router: with --ros2 and no mode or listener said, be its client
    // (of rmw_zenohd's default endpoint unless --connect names another).
    let ros2_client =
        cx.ros_domain.is_some() && !from_file && args.mode.is_none() && listen.is_empty();
    if let Some(mode) = args.mode {
        insert(&mut config, "mode", mode.as_str().into())?;
    } else if ros2_client {
        insert(&mut config, "mode", "client".into())?;
        if connect.is_empty() {
            insert(
                &mut config,
                "connect/endpoints",
                serde_json::json!([ROS2_ROUTER]),
            )?;
        }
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
    let exposed: Vec<String> = listen
        .iter()
        .filter(|s| EndPoint::from_str(s).map_or(true, |ep| !is_loopback(&ep)))
        .cloned()
        .collect();
    let (security, warnings) = secure(&mut config, args, cx, &listen, &connect, &exposed)?;
    Ok(Built {
        config,
        mode,
        listen,
        connect,
        multicast_scouting,
        security,
        warnings,
    })
}

/// TLS, user/password authentication and access control, and the check that no listener
/// beyond loopback lets anyone in unauthenticated.
fn secure(
    config: &mut zenoh::Config,
    args: &ZenohArgs,
    cx: &Scope,
    listen: &[String],
    connect: &[String],
    exposed: &[String],
) -> Result<(String, Vec<String>)> {
    let is_tls = |s: &String| s.starts_with("tls/");
    let mut said = Vec::new();
    let mut warnings = Vec::new();
    let tls_used = listen.iter().chain(connect).any(is_tls);
    let mtls = tls_used && args.tls_certificate.is_some() && !args.tls_no_client_auth;
    if let (Some(cert), Some(key)) = (&args.tls_certificate, &args.tls_private_key) {
        let cert = check_readable("--tls-certificate", cert)?;
        check_private("--tls-private-key", key)?;
        let key = check_readable("--tls-private-key", key)?;
        for side in ["listen", "connect"] {
            insert(
                config,
                &format!("transport/link/tls/{side}_certificate"),
                cert.clone().into(),
            )?;
            insert(
                config,
                &format!("transport/link/tls/{side}_private_key"),
                key.clone().into(),
            )?;
        }
    } else if listen.iter().any(is_tls) {
        bail!(
            "--listen on tls/ needs this bridge's certificate: --tls-certificate FILE --tls-private-key FILE (`evgest certs --cell CELL --out DIR` makes them)"
        );
    }
    if let Some(ca) = &args.tls_root_ca {
        let ca = check_readable("--tls-root-ca", ca)?;
        insert(config, "transport/link/tls/root_ca_certificate", ca.into())?;
    } else if mtls && listen.iter().any(is_tls) {
        bail!(
            "TLS with client certificates needs the authority that signed them: --tls-root-ca FILE (or --tls-no-client-auth with --zenoh-users)"
        );
    }
    if tls_used {
        insert(config, "transport/link/tls/enable_mtls", mtls.into())?;
        said.push(if mtls {
            "TLS with client certificates"
        } else {
            "TLS"
        });
    }
    if let Some(users) = &args.zenoh_users {
        check_private("--zenoh-users", users)?;
        let text = std::fs::read_to_string(users)
            .with_context(|| format!("--zenoh-users {}", users.display()))?;
        let bad = text.lines().enumerate().find(|(_, l)| {
            !l.trim().is_empty()
                && l.split_once(':')
                    .is_none_or(|(u, p)| u.trim().is_empty() || p.trim().is_empty())
        });
        if let Some((n, _)) = bad {
            bail!(
                "--zenoh-users {} line {}: not `user:password`",
                users.display(),
                n + 1
            );
        }
        insert(
            config,
            "transport/auth/usrpwd/dictionary_file",
            users.display().to_string().into(),
        )?;
        said.push("user/password");
    }
    if let Some(file) = &args.zenoh_credentials {
        check_private("--zenoh-credentials", file)?;
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("--zenoh-credentials {}", file.display()))?;
        let Some((user, password)) = text.trim().split_once(':') else {
            bail!(
                "--zenoh-credentials {}: not one line `user:password`",
                file.display()
            );
        };
        insert(config, "transport/auth/usrpwd/user", user.trim().into())?;
        insert(
            config,
            "transport/auth/usrpwd/password",
            password.trim().into(),
        )?;
    }
    let authenticated = |ep: &String| (is_tls(ep) && mtls) || args.zenoh_users.is_some();
    if let Some(open) = exposed.iter().find(|ep| !authenticated(ep))
        && !args.allow_plain_network
    {
        bail!(
            "--listen {open}: beyond loopback anyone who reaches the port would receive this cell's classifications; authenticate who connects with TLS client certificates (a tls/ endpoint with --tls-certificate, --tls-private-key, --tls-root-ca) or --zenoh-users FILE, or listen on loopback; on an isolated lab network --allow-plain-network"
        );
    }
    for ep in exposed.iter().filter(|ep| !is_tls(ep)) {
        warnings.push(format!(
            "listening on {ep} without TLS: what the bridge sends can be read on the network (use a tls/ endpoint)"
        ));
    }
    let file_acl = config
        .get_json("access_control/enabled")
        .ok()
        .and_then(|j| serde_json::from_str::<bool>(&j).ok())
        .unwrap_or(false);
    if args.no_access_control {
        said.push("access control OFF");
        warnings.push(
            "access control is off (--no-access-control): any remote may put on this cell's keys, and a robot would act on it"
                .into(),
        );
    } else if file_acl && args.zenoh_config.is_some() {
        said.push("access control from --zenoh-config");
    } else {
        insert(
            config,
            "access_control",
            crate::access::rules(&cx.cell_keys, cx.ros_domain),
        )?;
        said.push("access control: remotes may only subscribe");
    }
    Ok((said.join(", "), warnings))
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
            tls_certificate: None,
            tls_private_key: None,
            tls_root_ca: None,
            tls_no_client_auth: false,
            zenoh_users: None,
            zenoh_credentials: None,
            no_access_control: false,
            allow_plain_network: true,
        }
    }

    fn plain_scope() -> Scope {
        Scope {
            cell_keys: "evgest/cell1".into(),
            ros_domain: None,
        }
    }

    fn build_plain(a: &ZenohArgs) -> Result<Built> {
        build(a, &plain_scope())
    }

    #[test]
    fn defaults_are_loopback_peer_without_multicast() {
        let b = build_plain(&args(&[], &[])).unwrap();
        assert_eq!(b.mode, "peer");
        assert_eq!(b.listen, vec![DEFAULT_LISTEN.to_string()]);
        assert!(b.connect.is_empty());
        assert!(!b.multicast_scouting);
        assert!(b.warnings.is_empty());
        assert_eq!(b.security, "access control: remotes may only subscribe");
    }

    #[test]
    fn flags_are_applied_and_exposure_is_seen() {
        let b = build_plain(&args(
            &["tcp/0.0.0.0:7447", "tcp/[::1]:7448", "tcp/localhost:7449"],
            &["tcp/192.168.1.10:7447"],
        ))
        .unwrap();
        assert_eq!(b.listen.len(), 3);
        assert_eq!(b.warnings.len(), 1);
        assert!(b.warnings[0].contains("tcp/0.0.0.0:7447 without TLS"));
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
            let e = build_plain(&args(&[ep], &[])).err().unwrap().to_string();
            assert!(e.contains("--listen") && e.contains(why), "{ep}: {e}");
        }
        let e = build_plain(&args(&[], &["nonsense"]))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--connect 'nonsense'"), "{e}");
    }

    #[test]
    fn client_mode_needs_a_router() {
        let mut a = args(&[], &[]);
        a.mode = Some(Mode::Client);
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(e.contains("--connect"), "{e}");
        a.connect = vec!["tcp/127.0.0.1:7447".into()];
        let b = build_plain(&a).unwrap();
        assert_eq!(b.mode, "client");
        assert!(b.listen.is_empty());
        a.listen = vec!["tcp/127.0.0.1:7448".into()];
        assert!(build_plain(&a).is_err());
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
        let b = build_plain(&a).unwrap();
        assert_eq!(b.listen, vec!["tcp/127.0.0.1:7550".to_string()]);
        assert!(b.multicast_scouting);
        a.no_multicast_scouting = true;
        a.listen = vec!["tcp/127.0.0.1:7551".into()];
        let b = build_plain(&a).unwrap();
        assert_eq!(b.listen, vec!["tcp/127.0.0.1:7551".to_string()]);
        assert!(!b.multicast_scouting);
        std::fs::write(&path, "{ mode: 'peer', nonsense_key: 1 }").unwrap();
        a.listen.clear();
        let e = format!("{:#}", build_plain(&a).err().unwrap());
        assert!(e.contains("--zenoh-config"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unauthenticated_exposure_is_refused_with_what_to_set() {
        let mut a = args(&["tcp/0.0.0.0:7447"], &[]);
        a.allow_plain_network = false;
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(
            e.contains("--listen tcp/0.0.0.0:7447") && e.contains("--zenoh-users"),
            "{e}"
        );
        // Loopback needs nothing.
        a.listen = vec!["tcp/127.0.0.1:7447".into()];
        assert!(build_plain(&a).is_ok());
        a.listen = vec!["tls/0.0.0.0:7447".into()];
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(e.contains("--tls-certificate"), "{e}");
    }

    #[test]
    fn tls_files_are_checked_and_secrets_must_be_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("evgest-bridge-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (cert, key, ca) = (dir.join("b.pem"), dir.join("b.key"), dir.join("ca.pem"));
        for f in [&cert, &key, &ca] {
            std::fs::write(f, "-----BEGIN-----").unwrap();
        }
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
        let mut a = args(&["tls/0.0.0.0:7447"], &[]);
        a.allow_plain_network = false;
        a.tls_certificate = Some(cert.clone());
        a.tls_private_key = Some(key.clone());
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(
            e.contains("readable by others") && e.contains("chmod 600"),
            "{e}"
        );
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(e.contains("--tls-root-ca"), "{e}");
        a.tls_root_ca = Some(ca.clone());
        let b = build_plain(&a).unwrap();
        assert!(
            b.security.starts_with("TLS with client certificates"),
            "{}",
            b.security
        );
        assert!(b.warnings.is_empty(), "{:?}", b.warnings);
        let mtls = b.config.get_json("transport/link/tls/enable_mtls").unwrap();
        assert_eq!(mtls, "true");
        // Without client certificates, TLS alone authenticates no one.
        a.tls_no_client_auth = true;
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(e.contains("authenticate who connects"), "{e}");
        let users = dir.join("users");
        std::fs::write(&users, "robot1:secret\nnot a line\n").unwrap();
        std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
        a.zenoh_users = Some(users.clone());
        let e = build_plain(&a).err().unwrap().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::write(&users, "robot1:secret\n").unwrap();
        let b = build_plain(&a).unwrap();
        assert_eq!(
            b.security,
            "TLS, user/password, access control: remotes may only subscribe"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn with_ros2_the_bridge_is_a_client_of_the_router_and_binds_nothing() {
        let cx = Scope {
            cell_keys: "evgest/cell1".into(),
            ros_domain: Some(0),
        };
        let b = build(&args(&[], &[]), &cx).unwrap();
        assert_eq!(b.mode, "client");
        assert_eq!(b.connect, vec![ROS2_ROUTER.to_string()]);
        assert!(b.listen.is_empty());
        let acl = b.config.get_json("access_control/rules").unwrap();
        assert!(acl.contains("@ros2_lv/0/**"), "{acl}");
        // Said otherwise, as said.
        let b = build(&args(&["tcp/127.0.0.1:7500"], &[]), &cx).unwrap();
        assert_eq!(b.mode, "peer");
        let mut off = args(&[], &[]);
        off.no_access_control = true;
        let b = build(&off, &plain_scope()).unwrap();
        assert!(b.config.get_json("access_control/enabled").unwrap() == "false");
        assert!(b.warnings[0].contains("access control is off"));
    }
}
