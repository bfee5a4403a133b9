//! SROS2 keystores as `ros2 security create_keystore` / `create_enclave` make them (sros2
//! 0.13), for tests and for a lab without a ROS installation:
//!
//! ```text
//! DIR/public/ca.cert.pem            the CA (ECDSA P-256, self-signed, CN=sros2CA, 10 years)
//! DIR/public/identity_ca.cert.pem    -> ca.cert.pem
//! DIR/public/permissions_ca.cert.pem -> ca.cert.pem
//! DIR/private/ca.key.pem            its key (PKCS#8 PEM, unencrypted)
//! DIR/private/identity_ca.key.pem    -> ca.key.pem
//! DIR/private/permissions_ca.key.pem -> ca.key.pem
//! DIR/enclaves/governance.xml       sros2's default: authentication, discovery and
//!                                    liveliness encrypted, RTPS signed, topics encrypted
//! DIR/enclaves/governance.p7s       signed by the permissions CA (S/MIME, detached, text)
//! DIR/enclaves/NAME/cert.pem        the enclave's identity, CN=NAME, issued by the identity CA
//! DIR/enclaves/NAME/key.pem         its key
//! DIR/enclaves/NAME/permissions.xml every topic, service and action of the domain
//! DIR/enclaves/NAME/permissions.p7s signed by the permissions CA
//! DIR/enclaves/NAME/{identity_ca.cert.pem, permissions_ca.cert.pem, governance.p7s} -> the above
//! ```
//!
//! The enclave directory holds every file the DDS Security plugins read under the names
//! rmw uses (`ROS_SECURITY_KEYSTORE` + `ROS_SECURITY_ENCLAVE_OVERRIDE`).
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::io::Write;
use std::path::{Component, Path, PathBuf};

use openssl::asn1::{Asn1Integer, Asn1Time};
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::BasicConstraints;
use openssl::x509::{X509, X509NameBuilder};

/// The common name of the keystore's CA (sros2's).
pub const CA_COMMON_NAME: &str = "sros2CA";
/// How long certificates are valid, days (sros2's 3650).
pub const VALIDITY_DAYS: u32 = 3650;

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// Where.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// OpenSSL refused (key generation, a certificate, a signature).
    #[error("{what}: {source}")]
    Crypto {
        /// What was being made.
        what: String,
        /// OpenSSL's errors.
        source: openssl::error::ErrorStack,
    },
    /// The directory is already a keystore.
    #[error("{0}: already a keystore (public/, private/ and enclaves/governance.p7s are there)")]
    Exists(PathBuf),
    /// The directory is not a keystore.
    #[error(
        "{path}: not a keystore ({missing} is missing; `cbl security create-keystore` makes one)"
    )]
    NotAKeystore {
        /// The directory.
        path: PathBuf,
        /// The first file missing.
        missing: String,
    },
    /// An enclave that the DDS Security plugins would refuse (or that would reach nothing).
    #[error("enclave {dir}: {why}")]
    BadEnclave {
        /// The enclave's directory.
        dir: PathBuf,
        /// What is wrong, in words.
        why: String,
    },
    /// An enclave name that is not a ROS namespace.
    #[error(
        "enclave {0:?}: a name is a ROS namespace: `/` then names of letters, digits and `_` separated by `/` (e.g. /cbl/pilot)"
    )]
    BadName(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn crypto(what: &str) -> impl FnOnce(openssl::error::ErrorStack) -> Error + '_ {
    move |source| Error::Crypto {
        what: what.to_string(),
        source,
    }
}

/// The files a keystore must have to be one.
const KEYSTORE_FILES: [&str; 5] = [
    "public/permissions_ca.cert.pem",
    "public/identity_ca.cert.pem",
    "private/permissions_ca.key.pem",
    "private/identity_ca.key.pem",
    "enclaves/governance.p7s",
];

/// The first keystore file `dir` lacks, or `None` when it is a keystore.
pub fn missing_keystore_file(dir: &Path) -> Option<&'static str> {
    KEYSTORE_FILES.into_iter().find(|f| !dir.join(f).is_file())
}

/// Makes a keystore in `dir` (created if needed) for ROS domain `domain`; the files written.
pub fn create_keystore(dir: &Path, domain: u16) -> Result<Vec<PathBuf>> {
    if missing_keystore_file(dir).is_none() {
        return Err(Error::Exists(dir.to_path_buf()));
    }
    for sub in ["public", "private", "enclaves"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(io(&d))?;
    }
    let mut written = Vec::new();
    let key = new_key()?;
    let name = common_name(CA_COMMON_NAME)?;
    let cert = certificate(&name, &name, &key, &key, true)?;
    let key_path = dir.join("private/ca.key.pem");
    write_file(&key_path, &key_pem(&key)?)?;
    let cert_path = dir.join("public/ca.cert.pem");
    write_file(
        &cert_path,
        &cert.to_pem().map_err(crypto("the CA's certificate"))?,
    )?;
    written.extend([key_path, cert_path]);
    for (dir_name, link, target) in [
        ("public", "identity_ca.cert.pem", "ca.cert.pem"),
        ("public", "permissions_ca.cert.pem", "ca.cert.pem"),
        ("private", "identity_ca.key.pem", "ca.key.pem"),
        ("private", "permissions_ca.key.pem", "ca.key.pem"),
    ] {
        let path = dir.join(dir_name).join(link);
        symlink(Path::new(target), &path)?;
        written.push(path);
    }
    let governance = governance_xml(domain);
    let xml_path = dir.join("enclaves/governance.xml");
    write_file(&xml_path, governance.as_bytes())?;
    let p7s_path = dir.join("enclaves/governance.p7s");
    write_file(&p7s_path, &sign_smime(&cert, &key, governance.as_bytes())?)?;
    written.extend([xml_path, p7s_path]);
    Ok(written)
}

/// Whether `name` is a ROS namespace an enclave can have (`/a/b_c`).
pub fn is_enclave_name(name: &str) -> bool {
    let Some(rest) = name.strip_prefix('/') else {
        return false;
    };
    rest.is_empty()
        || rest.split('/').all(|part| {
            let mut chars = part.chars();
            chars
                .next()
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        })
}

/// The directory of enclave `name` in keystore `dir`.
pub fn enclave_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("enclaves").join(name.trim_start_matches('/'))
}

/// Makes enclave `name` (a ROS namespace, `/cbl/pilot`) in keystore `dir` for domain `domain`:
/// an identity issued by the keystore's identity CA and permissions for every topic, service
/// and action, signed by its permissions CA; the files written. An identity already there is
/// kept (as sros2 does); the permissions are made again.
pub fn create_enclave(dir: &Path, name: &str, domain: u16) -> Result<Vec<PathBuf>> {
    if let Some(missing) = missing_keystore_file(dir) {
        return Err(Error::NotAKeystore {
            path: dir.to_path_buf(),
            missing: missing.to_string(),
        });
    }
    if !is_enclave_name(name) || name == "/" {
        return Err(Error::BadName(name.to_string()));
    }
    let enclave = enclave_dir(dir, name);
    std::fs::create_dir_all(&enclave).map_err(io(&enclave))?;
    let depth = Path::new(name.trim_start_matches('/'))
        .components()
        .filter(|c| matches!(c, Component::Normal(_)))
        .count();
    let up = "../".repeat(depth + 1);
    let mut written = Vec::new();
    for (link, target) in [
        (
            "identity_ca.cert.pem",
            format!("{up}public/identity_ca.cert.pem"),
        ),
        (
            "permissions_ca.cert.pem",
            format!("{up}public/permissions_ca.cert.pem"),
        ),
        (
            "governance.p7s",
            format!("{}governance.p7s", "../".repeat(depth)),
        ),
    ] {
        let path = enclave.join(link);
        symlink(Path::new(&target), &path)?;
        written.push(path);
    }
    let identity_ca = read_cert(&dir.join("public/identity_ca.cert.pem"))?;
    let identity_key = read_key(&dir.join("private/identity_ca.key.pem"))?;
    let cert_path = enclave.join("cert.pem");
    let key_path = enclave.join("key.pem");
    let cert = if cert_path.is_file() && key_path.is_file() {
        read_cert(&cert_path)?
    } else {
        let key = new_key()?;
        let subject = common_name(name)?;
        let cert = certificate(
            &subject,
            identity_ca.subject_name(),
            &key,
            &identity_key,
            false,
        )?;
        write_file(&key_path, &key_pem(&key)?)?;
        write_file(
            &cert_path,
            &cert.to_pem().map_err(crypto("the enclave's certificate"))?,
        )?;
        written.extend([key_path, cert_path]);
        cert
    };
    let permissions = permissions_xml(
        name,
        domain,
        &asn1_iso(cert.not_before()),
        &asn1_iso(cert.not_after()),
    );
    let xml_path = enclave.join("permissions.xml");
    write_file(&xml_path, permissions.as_bytes())?;
    let permissions_ca = read_cert(&dir.join("public/permissions_ca.cert.pem"))?;
    let permissions_key = read_key(&dir.join("private/permissions_ca.key.pem"))?;
    let p7s_path = enclave.join("permissions.p7s");
    write_file(
        &p7s_path,
        &sign_smime(&permissions_ca, &permissions_key, permissions.as_bytes())?,
    )?;
    written.extend([xml_path, p7s_path]);
    Ok(written)
}

/// The files an enclave directory holds, under the names rmw gives the DDS Security plugins.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// What [`check_enclave`] found in a usable enclave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnclaveIdentity {
    /// The identity's subject (`CN=/cbl/fly`).
    pub subject: String,
    /// Its certificate's last day (`2036-12-18T09:54:56`).
    pub not_after: String,
}

/// Whether the enclave in `dir` can join a secured graph: every file there, the key a PKCS#8
/// key without a password (what RustDDS reads) that belongs to the certificate, the certificate
/// issued by the identity CA and valid now, the governance and permissions signed by the
/// permissions CA. The first problem found, named, is the error.
pub fn check_enclave(dir: &Path) -> Result<EnclaveIdentity> {
    let bad = |why: String| Error::BadEnclave {
        dir: dir.to_path_buf(),
        why,
    };
    if !dir.is_dir() {
        return Err(bad("no such directory".into()));
    }
    let missing: Vec<&str> = ENCLAVE_FILES
        .into_iter()
        .filter(|f| !dir.join(f).is_file())
        .collect();
    if !missing.is_empty() {
        return Err(bad(format!(
            "{} missing (an enclave has {}; `cbl security create-enclave` makes one)",
            missing.join(", "),
            ENCLAVE_FILES.join(", ")
        )));
    }
    let read = |name: &str| std::fs::read(dir.join(name)).map_err(io(&dir.join(name)));
    let pem_cert = |name: &str| -> Result<X509> {
        X509::from_pem(&read(name)?).map_err(|_| bad(format!("{name} is not a PEM certificate")))
    };
    let identity_ca = pem_cert("identity_ca.cert.pem")?;
    let permissions_ca = pem_cert("permissions_ca.cert.pem")?;
    let cert = pem_cert("cert.pem")?;
    let key_pem = read("key.pem")?;
    let key_text = String::from_utf8_lossy(&key_pem);
    if key_text.contains("BEGIN EC PRIVATE KEY") {
        return Err(bad(
            "key.pem is a SEC1 \"EC PRIVATE KEY\"; the DDS Security of cbl (RustDDS) reads \
             PKCS#8: `openssl pkcs8 -topk8 -nocrypt -in key.pem -out key8.pem`, then use key8.pem"
                .into(),
        ));
    }
    if key_text.contains("BEGIN ENCRYPTED PRIVATE KEY") {
        return Err(bad(
            "key.pem is encrypted; rmw reads the enclave's key without a password".into(),
        ));
    }
    let key = PKey::private_key_from_pem(&key_pem)
        .map_err(|_| bad("key.pem is not a PEM private key".into()))?;
    let public = cert
        .public_key()
        .map_err(|_| bad("cert.pem has no usable public key".into()))?;
    if !public.public_eq(&key) {
        return Err(bad("key.pem is not the key of cert.pem".into()));
    }
    let ca_key = identity_ca
        .public_key()
        .map_err(|_| bad("identity_ca.cert.pem has no usable public key".into()))?;
    if !cert.verify(&ca_key).unwrap_or(false) {
        return Err(bad(
            "cert.pem was not issued by identity_ca.cert.pem (another keystore's identity?)".into(),
        ));
    }
    let now = Asn1Time::days_from_now(0).map_err(crypto("the time now"))?;
    if cert.not_after() < now {
        return Err(bad(format!(
            "cert.pem expired on {} (UTC)",
            asn1_iso(cert.not_after())
        )));
    }
    if cert.not_before() > now {
        return Err(bad(format!(
            "cert.pem is not valid before {} (UTC)",
            asn1_iso(cert.not_before())
        )));
    }
    for document in ["governance.p7s", "permissions.p7s"] {
        verify_smime(&read(document)?, &permissions_ca).map_err(|why| {
            bad(format!(
                "{document} is not signed by permissions_ca.cert.pem ({why})"
            ))
        })?;
    }
    let subject = cert
        .subject_name()
        .entries()
        .map(|e| {
            let key = e.object().nid().short_name().unwrap_or("?");
            let value = e.data().to_string().unwrap_or_default();
            format!("{key}={value}")
        })
        .collect::<Vec<_>>()
        .join(", ");
    Ok(EnclaveIdentity {
        subject,
        not_after: asn1_iso(cert.not_after()),
    })
}

/// Verifies an S/MIME document signed by `ca` (as `openssl smime -verify -CAfile ca`).
fn verify_smime(document: &[u8], ca: &X509) -> std::result::Result<(), String> {
    use openssl::x509::store::X509StoreBuilder;
    let (p7, content) = Pkcs7::from_smime(document).map_err(|_| "not S/MIME".to_string())?;
    let mut store = X509StoreBuilder::new().map_err(|e| e.to_string())?;
    store.add_cert(ca.clone()).map_err(|e| e.to_string())?;
    let store = store.build();
    let certs = Stack::new().map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    p7.verify(
        &certs,
        &store,
        content.as_deref(),
        Some(&mut out),
        Pkcs7Flags::TEXT,
    )
    .map_err(|_| "its signature does not verify".to_string())
}

/// The X.509 name `CN=cn`.
fn common_name(cn: &str) -> Result<openssl::x509::X509Name> {
    X509NameBuilder::new()
        .and_then(|mut b| {
            b.append_entry_by_nid(Nid::COMMONNAME, cn)?;
            Ok(b.build())
        })
        .map_err(|source| Error::Crypto {
            what: format!("the name CN={cn}"),
            source,
        })
}

/// An ECDSA P-256 key (prime256v1, as DDS Security 9.3.1 asks).
fn new_key() -> Result<PKey<Private>> {
    EcGroup::from_curve_name(Nid::X9_62_PRIME256V1)
        .and_then(|g| EcKey::generate(&g))
        .and_then(PKey::from_ec_key)
        .map_err(crypto("an ECDSA P-256 key"))
}

fn key_pem(key: &PKey<Private>) -> Result<Vec<u8>> {
    key.private_key_to_pem_pkcs8()
        .map_err(crypto("a PKCS#8 private key"))
}

/// A certificate of `subject`'s `key`, issued by `issuer` with `issuer_key`: SHA-256, valid
/// from a day ago for [`VALIDITY_DAYS`], a random serial; a CA (path length 1, critical) or not.
fn certificate(
    subject: &openssl::x509::X509NameRef,
    issuer: &openssl::x509::X509NameRef,
    key: &PKey<Private>,
    issuer_key: &PKey<Private>,
    ca: bool,
) -> Result<X509> {
    let build = || -> std::result::Result<X509, openssl::error::ErrorStack> {
        let mut b = X509::builder()?;
        b.set_version(2)?;
        let mut serial = BigNum::new()?;
        serial.rand(159, MsbOption::MAYBE_ZERO, false)?;
        let serial = Asn1Integer::from_bn(&serial)?;
        b.set_serial_number(&serial)?;
        b.set_subject_name(subject)?;
        b.set_issuer_name(issuer)?;
        b.set_pubkey(key)?;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let day = 86_400;
        let not_before = Asn1Time::from_unix(i64::try_from(now - day).unwrap_or(0))?;
        b.set_not_before(&not_before)?;
        let not_after = Asn1Time::days_from_now(VALIDITY_DAYS)?;
        b.set_not_after(&not_after)?;
        if ca {
            b.append_extension(BasicConstraints::new().critical().ca().pathlen(1).build()?)?;
        } else {
            b.append_extension(BasicConstraints::new().build()?)?;
        }
        b.sign(issuer_key, MessageDigest::sha256())?;
        Ok(b.build())
    };
    build().map_err(crypto("a certificate"))
}

/// `data` signed by `cert`'s `key` as `openssl smime -sign -text` signs it (detached,
/// multipart/signed), SHA-256 — the form DDS Security reads governance and permissions in.
fn sign_smime(cert: &X509, key: &PKey<Private>, data: &[u8]) -> Result<Vec<u8>> {
    let flags = Pkcs7Flags::TEXT | Pkcs7Flags::DETACHED;
    let certs = Stack::new().map_err(crypto("a certificate stack"))?;
    Pkcs7::sign(cert, key, &certs, data, flags)
        .and_then(|p7| p7.to_smime(data, flags))
        .map_err(crypto("an S/MIME signature"))
}

fn read_cert(path: &Path) -> Result<X509> {
    let pem = std::fs::read(path).map_err(io(path))?;
    X509::from_pem(&pem).map_err(|source| Error::Crypto {
        what: format!("{}: a PEM certificate", path.display()),
        source,
    })
}

fn read_key(path: &Path) -> Result<PKey<Private>> {
    let pem = std::fs::read(path).map_err(io(path))?;
    PKey::private_key_from_pem(&pem).map_err(|source| Error::Crypto {
        what: format!("{}: a PEM private key", path.display()),
        source,
    })
}

/// An ASN.1 time as DDS Security's permissions want it: `2026-12-20T10:00:00`.
fn asn1_iso(t: &openssl::asn1::Asn1TimeRef) -> String {
    let epoch = Asn1Time::from_unix(0).ok();
    let seconds = epoch
        .and_then(|e| e.diff(t).ok())
        .map_or(0, |d| i64::from(d.days) * 86_400 + i64::from(d.secs));
    let days = seconds.div_euclid(86_400);
    let rem = seconds.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Days since 1970-01-01 as (year, month, day) (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = u32::try_from(doy - (153 * mp + 2) / 5 + 1).unwrap_or(1);
    let m = u32::try_from(if mp < 10 { mp + 3 } else { mp - 9 }).unwrap_or(1);
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// sros2's default governance (policy/defaults/dds/governance.xml) for `domain`.
pub fn governance_xml(domain: u16) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id>{domain}</id>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    )
}

/// The permissions sros2's default policy (every topic, service and action: `/*`) gives
/// enclave `name` on `domain`, valid as its certificate is: ROS topics (`rt/`), service
/// requests and replies (`rq/`, `rr/`, also an action's), and `ros_discovery_info`.
pub fn permissions_xml(name: &str, domain: u16, not_before: &str, not_after: &str) -> String {
    let name = xml_escape(name);
    let topics = "          <topics>\n            <topic>rq/*</topic>\n            <topic>rr/*</topic>\n            <topic>rt/*</topic>\n          </topics>\n";
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>CN={name}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id>{domain}</id>
        </domains>
        <publish>
{topics}        </publish>
        <subscribe>
{topics}        </subscribe>
      </allow_rule>
      <allow_rule>
        <domains>
          <id>{domain}</id>
        </domains>
        <publish>
          <topics>
            <topic>ros_discovery_info</topic>
          </topics>
        </publish>
        <subscribe>
          <topics>
            <topic>ros_discovery_info</topic>
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#
    )
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes `bytes` to `path` through a temporary file in the same directory, renamed: private
/// keys readable by their owner only (0600), the rest by all (0644).
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(io(dir))?;
    tmp.write_all(bytes).map_err(io(path))?;
    let private = path
        .file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with("key.pem"));
    let mode = if private { 0o600 } else { 0o644 };
    tmp.as_file()
        .set_permissions(std::fs::Permissions::from_mode(mode))
        .map_err(io(path))?;
    tmp.persist(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e.error,
    })?;
    Ok(())
}

/// A relative symbolic link `path` → `target`, replacing one there.
fn symlink(target: &Path, path: &Path) -> Result<()> {
    if path.symlink_metadata().is_ok() {
        std::fs::remove_file(path).map_err(io(path))?;
    }
    std::os::unix::fs::symlink(target, path).map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enclave_names_are_ros_namespaces() {
        for ok in ["/cbl", "/cbl/pilot", "/_a/b1"] {
            assert!(is_enclave_name(ok), "{ok}");
        }
        for bad in ["cbl", "/cbl/", "/1a", "/a b", "/a/../b", "//a", "/a/-"] {
            assert!(!is_enclave_name(bad), "{bad}");
        }
    }

    #[test]
    fn dates_are_iso_as_permissions_want_them() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_443), (2025, 12, 21));
        let t = Asn1Time::from_unix(1_766_310_896).unwrap();
        assert_eq!(asn1_iso(&t), "2025-12-21T09:54:56");
    }

    #[test]
    fn a_keystore_and_an_enclave_in_the_layout_of_ros2_security() {
        let dir = tempfile::tempdir().unwrap();
        let ks = dir.path().join("keystore");
        let written = create_keystore(&ks, 7).unwrap();
        assert_eq!(written.len(), 8);
        assert!(missing_keystore_file(&ks).is_none());
        assert!(matches!(create_keystore(&ks, 7), Err(Error::Exists(_))));
        assert_eq!(
            std::fs::read_link(ks.join("public/identity_ca.cert.pem")).unwrap(),
            Path::new("ca.cert.pem")
        );
        create_enclave(&ks, "/cbl/pilot", 7).unwrap();
        let enclave = ks.join("enclaves/cbl/pilot");
        for f in [
            "cert.pem",
            "key.pem",
            "permissions.xml",
            "permissions.p7s",
            "identity_ca.cert.pem",
            "permissions_ca.cert.pem",
            "governance.p7s",
        ] {
            assert!(enclave.join(f).is_file(), "{f}");
        }
        assert_eq!(
            std::fs::read_link(enclave.join("governance.p7s")).unwrap(),
            Path::new("../../governance.p7s")
        );
        let cert = read_cert(&enclave.join("cert.pem")).unwrap();
        let ca = read_cert(&ks.join("public/ca.cert.pem")).unwrap();
        assert!(cert.verify(&ca.public_key().unwrap()).unwrap());
        let permissions = std::fs::read_to_string(enclave.join("permissions.xml")).unwrap();
        assert!(permissions.contains("<subject_name>CN=/cbl/pilot</subject_name>"));
        assert!(permissions.contains("<id>7</id>"));
        let key = std::fs::read_to_string(enclave.join("key.pem")).unwrap();
        assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"), "PKCS#8");
        // An identity there is kept; the permissions are made again.
        create_enclave(&ks, "/cbl/pilot", 7).unwrap();
        assert_eq!(
            read_cert(&enclave.join("cert.pem"))
                .unwrap()
                .to_der()
                .unwrap(),
            cert.to_der().unwrap()
        );
        assert!(matches!(
            create_enclave(&ks, "pilot", 7),
            Err(Error::BadName(_))
        ));
        assert!(matches!(
            create_enclave(dir.path(), "/a", 7),
            Err(Error::NotAKeystore { .. })
        ));
    }

    #[test]
    fn an_enclave_is_checked_as_the_security_plugins_would() {
        let dir = tempfile::tempdir().unwrap();
        let ks = dir.path().join("ks");
        create_keystore(&ks, 0).unwrap();
        create_enclave(&ks, "/cbl/fly", 0).unwrap();
        let enclave = ks.join("enclaves/cbl/fly");
        let identity = check_enclave(&enclave).unwrap();
        assert_eq!(identity.subject, "CN=/cbl/fly");
        let why = |dir: &Path| check_enclave(dir).unwrap_err().to_string();
        assert!(why(&ks.join("enclaves/nothing")).contains("no such directory"));
        // Another keystore's identity in this one's enclave.
        let other = dir.path().join("other");
        create_keystore(&other, 0).unwrap();
        create_enclave(&other, "/cbl/fly", 0).unwrap();
        let mixed = dir.path().join("mixed");
        std::fs::create_dir(&mixed).unwrap();
        for f in ENCLAVE_FILES {
            let from = if f == "cert.pem" || f == "key.pem" {
                &other
            } else {
                &ks
            };
            std::fs::copy(from.join("enclaves/cbl/fly").join(f), mixed.join(f)).unwrap();
        }
        assert!(
            why(&mixed).contains("not issued by identity_ca.cert.pem"),
            "{}",
            why(&mixed)
        );
        // The other keystore's key with this one's certificate.
        std::fs::copy(enclave.join("cert.pem"), mixed.join("cert.pem")).unwrap();
        assert!(
            why(&mixed).contains("not the key of cert.pem"),
            "{}",
            why(&mixed)
        );
        // Permissions signed by another CA.
        std::fs::copy(enclave.join("key.pem"), mixed.join("key.pem")).unwrap();
        std::fs::copy(
            other.join("enclaves/cbl/fly/permissions.p7s"),
            mixed.join("permissions.p7s"),
        )
        .unwrap();
        assert!(
            why(&mixed).contains("permissions.p7s is not signed"),
            "{}",
            why(&mixed)
        );
        // A SEC1 key, a missing file, garbage.
        let key =
            PKey::private_key_from_pem(&std::fs::read(enclave.join("key.pem")).unwrap()).unwrap();
        let sec1 = key.ec_key().unwrap().private_key_to_pem().unwrap();
        std::fs::write(mixed.join("key.pem"), sec1).unwrap();
        assert!(why(&mixed).contains("SEC1"), "{}", why(&mixed));
        std::fs::write(mixed.join("key.pem"), b"junk").unwrap();
        assert!(
            why(&mixed).contains("not a PEM private key"),
            "{}",
            why(&mixed)
        );
        std::fs::remove_file(mixed.join("governance.p7s")).unwrap();
        assert!(
            why(&mixed).contains("governance.p7s missing"),
            "{}",
            why(&mixed)
        );
        // An expired certificate.
        let ca_key = read_key(&ks.join("private/identity_ca.key.pem")).unwrap();
        let ca = read_cert(&ks.join("public/identity_ca.cert.pem")).unwrap();
        let mut b = X509::builder().unwrap();
        b.set_version(2).unwrap();
        b.set_subject_name(cert_subject(&enclave).as_ref()).unwrap();
        b.set_issuer_name(ca.subject_name()).unwrap();
        b.set_pubkey(&key).unwrap();
        b.set_not_before(&Asn1Time::from_unix(1_600_000_000).unwrap())
            .unwrap();
        b.set_not_after(&Asn1Time::from_unix(1_700_000_000).unwrap())
            .unwrap();
        b.sign(&ca_key, MessageDigest::sha256()).unwrap();
        std::fs::write(enclave.join("cert.pem"), b.build().to_pem().unwrap()).unwrap();
        assert!(
            why(&enclave).contains("expired on 2023-11-14T22:13:20"),
            "{}",
            why(&enclave)
        );
    }

    fn cert_subject(enclave: &Path) -> openssl::x509::X509Name {
        let cert = read_cert(&enclave.join("cert.pem")).unwrap();
        let mut name = X509NameBuilder::new().unwrap();
        for e in cert.subject_name().entries() {
            name.append_entry(e).unwrap();
        }
        name.build()
    }
}
