//! `evgest certs`: the certificates of one cell's Zenoh network, for TLS with mutual
//! authentication (docs/DEPLOYMENT.md, "Security").
//!
//! One certificate authority per cell signs the bridge's certificate (its common name
//! `evgest-bridge-<cell>`, valid for the names and addresses it is reached at) and one
//! client certificate per robot controller (`robot-<name>`), each with its key, in PEM, as
//! Zenoh's TLS links read them. The authority's key signs nothing else: kept, it lets
//! `--robot` add a controller later; deleted, no new certificate can join the cell. Keys
//! are written owner-only (0600), the folder 0700, and nothing that exists is overwritten
//! (the command says which file is in the way). Certificates are valid from the start of
//! this year for `--years`.

use anyhow::{Context, Result, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, date_time_ymd,
};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct CertsArgs {
    /// The cell's name (its bridge's `cell`).
    #[arg(long, default_value = "cell1")]
    pub cell: String,
    /// The folder to write into (made owner-only if new).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A robot controller to make a client certificate for (repeatable): robot-NAME.pem.
    #[arg(long, value_name = "NAME")]
    pub robot: Vec<String>,
    /// A host name or IP address robots reach the bridge at (repeatable; localhost and
    /// 127.0.0.1 are always in).
    #[arg(long, value_name = "HOST")]
    pub host: Vec<String>,
    /// How many years the certificates are valid.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=30))]
    pub years: u8,
}

/// The files of a cell's certificates, by role.
pub struct CellCertificates {
    pub ca: PathBuf,
    pub ca_key: PathBuf,
    pub bridge: PathBuf,
    pub bridge_key: PathBuf,
    pub robots: Vec<(PathBuf, PathBuf)>,
}

/// A certificate's common name for the bridge of `cell`.
pub fn bridge_name(cell: &str) -> String {
    format!("evgest-bridge-{cell}")
}

pub fn run(args: CertsArgs) -> Result<()> {
    let made = make(&args)?;
    println!("certificate authority: {}", made.ca.display());
    println!(
        "bridge ({}): {} {}",
        bridge_name(&args.cell),
        made.bridge.display(),
        made.bridge_key.display()
    );
    for (cert, key) in &made.robots {
        println!("robot: {} {}", cert.display(), key.display());
    }
    println!(
        "the CA's key, {}, only signs new certificates: keep it offline or delete it",
        made.ca_key.display()
    );
    Ok(())
}

fn check_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        bail!("{what} '{name}': use letters, digits, '-', '_' or '.'");
    }
    Ok(())
}

/// Makes the authority, the bridge's and each robot's certificate in `args.out`.
pub fn make(args: &CertsArgs) -> Result<CellCertificates> {
    check_name("--cell", &args.cell)?;
    for r in &args.robot {
        check_name("--robot", r)?;
    }
    let dir = &args.out;
    let names = |stem: &str| {
        (
            dir.join(format!("{stem}.pem")),
            dir.join(format!("{stem}.key")),
        )
    };
    let (ca, ca_key) = names("ca");
    let (bridge, bridge_key) = names(&bridge_name(&args.cell));
    let robots: Vec<_> = args
        .robot
        .iter()
        .map(|r| names(&format!("robot-{r}")))
        .collect();
    let ca_exists = ca.exists() && ca_key.exists();
    let mut to_write: Vec<&Path> = robots.iter().flat_map(|(c, k)| [&**c, &**k]).collect();
    if !ca_exists {
        to_write.extend([&*ca, &*ca_key, &*bridge, &*bridge_key]);
    }
    if let Some(p) = to_write.iter().find(|p| p.exists()) {
        bail!(
            "{} exists: evgest certs never overwrites a certificate or key (move it away, \
             or name another --out)",
            p.display()
        );
    }
    create_private_dir(dir)?;
    // The authority's name and usages are the cell's, so a kept key signs as it did.
    let mut params = CertificateParams::new(Vec::<String>::new())?;
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params
        .distinguished_name
        .push(DnType::CommonName, format!("evgest {} CA", args.cell));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let issuer = if ca_exists {
        let key =
            std::fs::read_to_string(&ca_key).with_context(|| format!("{}", ca_key.display()))?;
        let key = KeyPair::from_pem(&key)
            .with_context(|| format!("{}: not a PEM private key", ca_key.display()))?;
        Issuer::new(params, key)
    } else {
        set_validity(&mut params, args.years);
        let key = KeyPair::generate()?;
        let cert = params.self_signed(&key)?;
        write_file(&ca, cert.pem().as_bytes(), 0o644)?;
        write_file(&ca_key, key.serialize_pem().as_bytes(), 0o600)?;
        Issuer::new(params, key)
    };
    let leaf = |cn: String, hosts: Vec<String>, usage: ExtendedKeyUsagePurpose| -> Result<_> {
        let mut params = CertificateParams::new(hosts)?;
        params.distinguished_name.push(DnType::CommonName, cn);
        params.use_authority_key_identifier_extension = true;
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        params.extended_key_usages = vec![usage];
        set_validity(&mut params, args.years);
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &issuer)?;
        Ok((cert.pem(), key.serialize_pem()))
    };
    if !ca_exists {
        let mut hosts = vec!["localhost".to_string(), "127.0.0.1".to_string()];
        hosts.extend(args.host.iter().cloned());
        let (cert, key) = leaf(
            bridge_name(&args.cell),
            hosts,
            ExtendedKeyUsagePurpose::ServerAuth,
        )?;
        write_file(&bridge, cert.as_bytes(), 0o644)?;
        write_file(&bridge_key, key.as_bytes(), 0o600)?;
    }
    for (r, (cert_path, key_path)) in args.robot.iter().zip(&robots) {
        let (cert, key) = leaf(
            format!("robot-{r}"),
            vec![format!("robot-{r}")],
            ExtendedKeyUsagePurpose::ClientAuth,
        )?;
        write_file(cert_path, cert.as_bytes(), 0o644)?;
        write_file(key_path, key.as_bytes(), 0o600)?;
    }
    Ok(CellCertificates {
        ca,
        ca_key,
        bridge,
        bridge_key,
        robots,
    })
}

/// Valid from January 1st of this year for `years` years.
fn set_validity(params: &mut CertificateParams, years: u8) {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // Mean Gregorian year; a day early at worst, so "this year" is never next year.
    let year = 1970 + ((secs.saturating_sub(2 * 86_400)) / 31_556_952) as i32;
    params.not_before = date_time_ymd(year, 1, 1);
    params.not_after = date_time_ymd(year + years as i32, 1, 1);
}

fn create_private_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    if dir.is_dir() {
        return Ok(());
    }
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("creating {}", dir.display()))
}

fn write_file(path: &Path, bytes: &[u8], mode: u32) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn args(dir: &Path, robots: &[&str]) -> CertsArgs {
        CertsArgs {
            cell: "cell1".into(),
            out: dir.to_path_buf(),
            robot: robots.iter().map(|s| s.to_string()).collect(),
            host: vec!["10.0.0.5".into()],
            years: 2,
        }
    }

    #[test]
    fn keys_are_owner_only_nothing_is_overwritten_and_robots_join_later() {
        let dir = std::env::temp_dir().join(format!("evgest-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let made = make(&args(&dir, &["arm1"])).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&dir), 0o700);
        for key in [&made.ca_key, &made.bridge_key, &made.robots[0].1] {
            assert_eq!(mode(key), 0o600, "{}", key.display());
            assert!(
                std::fs::read_to_string(key)
                    .unwrap()
                    .contains("PRIVATE KEY")
            );
        }
        assert!(
            std::fs::read_to_string(&made.bridge)
                .unwrap()
                .starts_with("-----BEGIN CERTIFICATE-----")
        );
        let e = make(&args(&dir, &["arm1"])).err().unwrap().to_string();
        assert!(e.contains("robot-arm1.pem exists"), "{e}");
        // A second robot, signed by the kept authority; the bridge's files stay as they were.
        let bridge_before = std::fs::read(&made.bridge).unwrap();
        let more = make(&args(&dir, &["arm2"])).unwrap();
        assert!(more.robots[0].0.exists());
        assert_eq!(std::fs::read(&made.bridge).unwrap(), bridge_before);
        let e = make(&CertsArgs {
            cell: "a/b".into(),
            ..args(&dir, &[])
        })
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("--cell 'a/b'"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
