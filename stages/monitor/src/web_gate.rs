//! Serving beyond loopback: TLS and authentication in front of the monitor's HTTP listeners
//! (the Prometheus endpoint, the Foxglove live view), configured the way Prometheus
//! exporters are: the exporter-toolkit web configuration file.
//!
//! ```yaml
//! tls_server_config:
//!   cert_file: /etc/evgest/monitor.pem
//!   key_file: /etc/evgest/monitor.key         # owner-only
//!   client_auth_type: RequireAndVerifyClientCert   # or NoClientCert (the default)
//!   client_ca_file: /etc/evgest/ca.pem
//! basic_auth_users:
//!   prometheus: $2y$10$...                     # bcrypt (htpasswd -nBC 10 prometheus)
//! ```
//!
//! A listener on loopback needs none of it. Beyond loopback it must have TLS and an
//! authentication (client certificates required, or basic-auth users), else the monitor
//! refuses to start and says what to set ([`check_exposure`]). The server behind the gate
//! (tiny_http, the Foxglove SDK's) listens on an ephemeral loopback port; [`Gate`] accepts
//! on the exposed address, completes the TLS handshake (verifying the client certificate
//! when required), reads the request head (at most 16 KiB, within 10 s), checks its
//! `Authorization: Basic` against the bcrypt hashes, answers 401 to a stranger, and
//! otherwise splices the connection to the loopback server (a WebSocket upgrade included).

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// The exporter-toolkit web configuration (the parts evgest implements; others refused).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebConfig {
    pub tls_server_config: Option<TlsServerConfig>,
    #[serde(default)]
    pub basic_auth_users: BTreeMap<String, String>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsServerConfig {
    pub cert_file: PathBuf,
    pub key_file: PathBuf,
    #[serde(default)]
    pub client_auth_type: ClientAuth,
    pub client_ca_file: Option<PathBuf>,
}

/// exporter-toolkit's `client_auth_type` values evgest takes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
pub enum ClientAuth {
    #[default]
    NoClientCert,
    RequireAndVerifyClientCert,
}

/// The most a request head may be before the gate answers it.
const MAX_HEAD: usize = 16 * 1024;
/// How long a client has to finish its TLS handshake and request head.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

impl WebConfig {
    /// Reads a web configuration file; relative paths in it are taken from its folder.
    pub fn read(path: &Path) -> Result<WebConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the web configuration {}", path.display()))?;
        let mut c: WebConfig = serde_norway::from_str(&text).with_context(|| {
            format!(
                "{}: not an exporter-toolkit web configuration (tls_server_config: cert_file, \
                 key_file, client_auth_type, client_ca_file; basic_auth_users: NAME: BCRYPT)",
                path.display()
            )
        })?;
        if c.tls_server_config.is_none() {
            bail!(
                "{}: no tls_server_config: evgest serves a web configuration over TLS only \
                 (without it, basic_auth_users would send passwords in the clear, and would be \
                 left unchecked)",
                path.display()
            );
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        if let Some(t) = &mut c.tls_server_config {
            for p in [&mut t.cert_file, &mut t.key_file]
                .into_iter()
                .chain(t.client_ca_file.as_mut())
            {
                if p.is_relative() {
                    *p = dir.join(&*p);
                }
            }
            if t.client_auth_type == ClientAuth::RequireAndVerifyClientCert
                && t.client_ca_file.is_none()
            {
                bail!(
                    "{}: client_auth_type RequireAndVerifyClientCert needs client_ca_file",
                    path.display()
                );
            }
        }
        for (user, hash) in &c.basic_auth_users {
            if bcrypt::verify("", hash).is_err() {
                bail!(
                    "{}: basic_auth_users.{user} is not a bcrypt hash (make one with \
                     `htpasswd -nBC 10 {user}`)",
                    path.display()
                );
            }
        }
        Ok(c)
    }

    /// Whoever connects must prove who they are.
    fn authenticates(&self) -> bool {
        !self.basic_auth_users.is_empty()
            || self
                .tls_server_config
                .as_ref()
                .is_some_and(|t| t.client_auth_type == ClientAuth::RequireAndVerifyClientCert)
    }
}

/// Refuses to serve `what` beyond loopback without TLS and an authentication, naming
/// `flag` (the option that takes a web configuration).
pub fn check_exposure(
    what: &str,
    addr: SocketAddr,
    web: Option<&WebConfig>,
    flag: &str,
) -> Result<()> {
    if addr.ip().is_loopback() {
        return Ok(());
    }
    let missing = match web {
        None => "TLS and an authentication",
        Some(w) if w.tls_server_config.is_none() => "TLS (tls_server_config)",
        Some(w) if !w.authenticates() => {
            "an authentication (basic_auth_users, or client_auth_type RequireAndVerifyClientCert)"
        }
        Some(_) => return Ok(()),
    };
    bail!(
        "{what} on {addr}: beyond loopback it needs {missing}: give {flag} FILE, a Prometheus \
         exporter web configuration (docs/DEPLOYMENT.md, \"Security\"), or serve on 127.0.0.1 \
         and tunnel (ssh -L)"
    )
}

/// Where a server ended up: the address its clients connect to, and whether that is the
/// TLS gate's.
pub struct Served {
    pub addr: SocketAddr,
    pub tls: bool,
}

/// Starts a server with `start` (which listens on the address it is given and returns the
/// one it bound): on `addr` itself, or, with a web configuration, on an ephemeral loopback
/// port behind a [`Gate`] on `addr`. The one way the Prometheus endpoint and the Foxglove
/// live view are put behind their gate.
pub fn serve(
    addr: SocketAddr,
    web: Option<WebConfig>,
    start: impl FnOnce(SocketAddr) -> Result<SocketAddr>,
) -> Result<Served> {
    match web {
        None => Ok(Served {
            addr: start(addr)?,
            tls: false,
        }),
        Some(web) => {
            let backend = start(SocketAddr::from(([127, 0, 0, 1], 0)))?;
            let gate = Gate::start(addr, backend, web)?;
            Ok(Served {
                addr: gate.addr,
                tls: true,
            })
        }
    }
}

/// A TLS and authentication gate on an exposed address in front of a loopback server.
pub struct Gate {
    pub addr: SocketAddr,
}

impl Gate {
    /// Listens on `listen` and splices each admitted connection to `backend`.
    pub fn start(listen: SocketAddr, backend: SocketAddr, web: WebConfig) -> Result<Gate> {
        let tls = web
            .tls_server_config
            .as_ref()
            .context("a gate needs tls_server_config")?;
        let acceptor = tokio_rustls::TlsAcceptor::from(Arc::new(server_config(tls)?));
        let socket = std::net::TcpListener::bind(listen)
            .with_context(|| format!("cannot listen on {listen}"))?;
        socket.set_nonblocking(true)?;
        let addr = socket.local_addr()?;
        let users = Arc::new(web.basic_auth_users);
        std::thread::Builder::new()
            .name(format!("gate {addr}"))
            .spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .expect("a tokio runtime");
                rt.block_on(async move {
                    let listener =
                        tokio::net::TcpListener::from_std(socket).expect("a tokio listener");
                    loop {
                        let Ok((tcp, peer)) = listener.accept().await else {
                            continue;
                        };
                        let (acceptor, users) = (acceptor.clone(), Arc::clone(&users));
                        tokio::spawn(async move {
                            if let Err(e) = admit(tcp, acceptor, &users, backend).await {
                                eprintln!("evgest-monitor: {addr}: refused {peer}: {e:#}");
                            }
                        });
                    }
                })
            })?;
        Ok(Gate { addr })
    }
}

fn server_config(t: &TlsServerConfig) -> Result<rustls::ServerConfig> {
    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::{CertificateDer, PrivateKeyDer};
    // ring, as Zenoh's TLS links use (aws-lc-rs, rustls's post-quantum default, needs CMake
    // and a C toolchain for every target, the edge box's included).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let certs = CertificateDer::pem_file_iter(&t.cert_file)
        .and_then(|i| i.collect::<Result<Vec<_>, _>>())
        .with_context(|| format!("cert_file {}: not PEM certificates", t.cert_file.display()))?;
    let key = PrivateKeyDer::from_pem_file(&t.key_file)
        .with_context(|| format!("key_file {}: not a PEM private key", t.key_file.display()))?;
    let builder = rustls::ServerConfig::builder_with_provider(Arc::clone(&provider))
        .with_safe_default_protocol_versions()?;
    let builder = match (&t.client_auth_type, &t.client_ca_file) {
        (ClientAuth::RequireAndVerifyClientCert, Some(ca)) => {
            let mut roots = rustls::RootCertStore::empty();
            for c in CertificateDer::pem_file_iter(ca)
                .with_context(|| format!("client_ca_file {}", ca.display()))?
            {
                roots.add(c.with_context(|| format!("client_ca_file {}", ca.display()))?)?;
            }
            let verifier = rustls::server::WebPkiClientVerifier::builder_with_provider(
                Arc::new(roots),
                provider,
            )
            .build()?;
            builder.with_client_cert_verifier(verifier)
        }
        _ => builder.with_no_client_auth(),
    };
    builder
        .with_single_cert(certs, key)
        .context("the certificate and key do not go together")
}

async fn admit(
    tcp: tokio::net::TcpStream,
    acceptor: tokio_rustls::TlsAcceptor,
    users: &BTreeMap<String, String>,
    backend: SocketAddr,
) -> Result<()> {
    let (mut tls, head) = tokio::time::timeout(HEAD_TIMEOUT, async {
        let mut tls = acceptor.accept(tcp).await.context("TLS handshake")?;
        let head = read_head(&mut tls).await?;
        Ok::<_, anyhow::Error>((tls, head))
    })
    .await
    .context("no request within 10 s")??;
    if !users.is_empty() && !authorized(&head, users) {
        tls.write_all(
            b"HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"evgest\"\r\n\
              Content-Length: 0\r\nConnection: close\r\n\r\n",
        )
        .await?;
        tls.shutdown().await.ok();
        bail!("no valid basic-auth credentials");
    }
    let mut inner = tokio::net::TcpStream::connect(backend).await?;
    inner.write_all(&head).await?;
    tokio::io::copy_bidirectional(&mut tls, &mut inner).await?;
    Ok(())
}

/// The bytes up to and including the end of the request head (`\r\n\r\n`).
async fn read_head(s: &mut (impl AsyncReadExt + Unpin)) -> Result<Vec<u8>> {
    let mut head = Vec::with_capacity(1024);
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        if head.len() >= MAX_HEAD {
            bail!("a request head over {MAX_HEAD} bytes");
        }
        if s.read(&mut byte).await? == 0 {
            bail!("closed before the end of its request head");
        }
        head.push(byte[0]);
    }
    Ok(head)
}

/// Whether the head's `Authorization: Basic` names a user whose bcrypt hash its password
/// matches.
pub fn authorized(head: &[u8], users: &BTreeMap<String, String>) -> bool {
    use base64::Engine;
    let text = String::from_utf8_lossy(head);
    let Some(value) = text.lines().find_map(|l| {
        let (name, value) = l.split_once(':')?;
        name.trim()
            .eq_ignore_ascii_case("authorization")
            .then(|| value.trim().to_string())
    }) else {
        return false;
    };
    let Some(encoded) = value
        .split_once(' ')
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("basic"))
        .map(|(_, e)| e.trim())
    else {
        return false;
    };
    let Ok(decoded) = base64::engine::general_purpose::STANDARD.decode(encoded) else {
        return false;
    };
    let decoded = String::from_utf8_lossy(&decoded);
    let Some((user, password)) = decoded.split_once(':') else {
        return false;
    };
    users
        .get(user)
        .is_some_and(|hash| bcrypt::verify(password, hash).unwrap_or(false))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn users() -> BTreeMap<String, String> {
        [("prometheus".to_string(), bcrypt::hash("s3cret", 4).unwrap())].into()
    }

    fn head(auth: &str) -> Vec<u8> {
        format!("GET /metrics HTTP/1.1\r\nHost: x\r\n{auth}\r\n\r\n").into_bytes()
    }

    #[test]
    fn basic_auth_takes_the_right_password_only() {
        use base64::Engine;
        let b64 = |s: &str| base64::engine::general_purpose::STANDARD.encode(s);
        let u = users();
        assert!(authorized(
            &head(&format!(
                "Authorization: Basic {}",
                b64("prometheus:s3cret")
            )),
            &u
        ));
        assert!(authorized(
            &head(&format!(
                "authorization: basic {}",
                b64("prometheus:s3cret")
            )),
            &u
        ));
        assert!(!authorized(
            &head(&format!("Authorization: Basic {}", b64("prometheus:guess"))),
            &u
        ));
        assert!(!authorized(
            &head(&format!("Authorization: Basic {}", b64("root:s3cret"))),
            &u
        ));
        assert!(!authorized(&head("Authorization: Bearer abc"), &u));
        assert!(!authorized(&head("X-Nothing: 1"), &u));
        assert!(!authorized(&head("Authorization: Basic %%%"), &u));
    }

    #[test]
    fn exposure_needs_tls_and_an_authentication() {
        let exposed: SocketAddr = "0.0.0.0:9898".parse().unwrap();
        let local: SocketAddr = "127.0.0.1:9898".parse().unwrap();
        assert!(check_exposure("metrics", local, None, "--x").is_ok());
        let e = check_exposure("metrics", exposed, None, "--x")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("TLS and an authentication") && e.contains("--x FILE"),
            "{e}"
        );
        let tls = TlsServerConfig {
            cert_file: "c".into(),
            key_file: "k".into(),
            client_auth_type: ClientAuth::NoClientCert,
            client_ca_file: None,
        };
        let mut w = WebConfig {
            tls_server_config: None,
            basic_auth_users: users(),
        };
        let e = check_exposure("metrics", exposed, Some(&w), "--x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs TLS"), "{e}");
        w.tls_server_config = Some(tls.clone());
        assert!(check_exposure("metrics", exposed, Some(&w), "--x").is_ok());
        w.basic_auth_users.clear();
        let e = check_exposure("metrics", exposed, Some(&w), "--x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs an authentication"), "{e}");
        w.tls_server_config = Some(TlsServerConfig {
            client_auth_type: ClientAuth::RequireAndVerifyClientCert,
            client_ca_file: Some("ca".into()),
            ..tls
        });
        assert!(check_exposure("metrics", exposed, Some(&w), "--x").is_ok());
    }

    #[test]
    fn a_web_configuration_without_tls_is_refused_rather_than_its_users_ignored() {
        let dir = std::env::temp_dir().join(format!("evgest-web-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("web.yml");
        let hash = bcrypt::hash("s3cret", 4).unwrap();
        std::fs::write(
            &file,
            format!("basic_auth_users:\n  prometheus: '{hash}'\n"),
        )
        .unwrap();
        let e = format!("{:#}", WebConfig::read(&file).unwrap_err());
        assert!(e.contains("no tls_server_config"), "{e}");
        std::fs::write(
            &file,
            "tls_server_config:\n  cert_file: c.pem\n  key_file: c.key\n",
        )
        .unwrap();
        let c = WebConfig::read(&file).unwrap();
        assert_eq!(c.tls_server_config.unwrap().cert_file, dir.join("c.pem"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
