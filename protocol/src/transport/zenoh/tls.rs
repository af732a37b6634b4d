//! TLS for the zenoh transport: the learner's certificate, which its actors pin.
//!
//! With TLS (`learner --tls`, `actor --tls FILE`) every link is a TLS 1.3 stream (zenoh's
//! `transport_tls`, rustls with ring) instead of clear TCP, on `tls/HOST:PORT` endpoints. The
//! token's user/password handshake still runs inside it: TLS makes the link private and proves
//! the learner to the actor; the token proves the actor to the learner.
//!
//! **The certificate.** The learner creates, once, a self-signed certificate and its ECDSA P-256
//! key ([`read_or_create_learner_certificate`], both files mode 0600 like the token) or is given
//! both by path. An actor trusts the learner's certificate itself: the copy it is given is its
//! only certificate authority of its own. zenoh also adds the web's public roots to every
//! actor's trust store, which would let anyone holding a public certificate for *some* name
//! pose as the learner if names were not checked; so names are checked (zenoh's
//! `verify_name_on_connect`, on): the learner's certificate names every address and name of the
//! host at creation ([`local_names`]) plus any given, and an actor must connect to one of them.
//! A public authority does not issue certificates for private addresses, and one for a public
//! name or address only to whoever controls it.
//!
//! Client certificates (mutual TLS) are not used: the token already proves the actor, inside
//! the private link.

use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};

use super::setup;
use crate::transport::TransportError;

/// The learner's certificate in its run directory, which actors are given (`actor --tls`).
pub const CERTIFICATE_FILE: &str = "learner-cert.pem";
/// The learner's private key in its run directory; it never leaves the learner's host.
pub const PRIVATE_KEY_FILE: &str = "learner-key.pem";

/// The TLS files of a zenoh session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohTls {
    /// The learner's certificate (PEM): the learner presents it, an actor pins it.
    pub certificate: PathBuf,
    /// The learner's private key (PEM); a learner needs it, an actor ignores it.
    pub private_key: Option<PathBuf>,
}

impl ZenohTls {
    /// A learner's files.
    pub fn learner(certificate: impl Into<PathBuf>, private_key: impl Into<PathBuf>) -> Self {
        Self {
            certificate: certificate.into(),
            private_key: Some(private_key.into()),
        }
    }

    /// An actor's: the learner's certificate, pinned.
    pub fn actor(certificate: impl Into<PathBuf>) -> Self {
        Self {
            certificate: certificate.into(),
            private_key: None,
        }
    }
}

/// Reads the learner's certificate and key, creating both if neither exists (a self-signed
/// certificate for `names`, both files mode 0600). Returns the names when it created them.
///
/// Exactly one of the two existing, a key others may read, a file that holds no certificate or
/// no key, and a key that is not the certificate's are errors naming the file.
pub fn read_or_create_learner_certificate(
    certificate: &Path,
    private_key: &Path,
    names: &[String],
) -> Result<Option<Vec<String>>, TransportError> {
    match (certificate.exists(), private_key.exists()) {
        (true, true) => check_learner_files(certificate, private_key).map(|()| None),
        (false, false) => create(certificate, private_key, names).map(Some),
        (true, false) | (false, true) => {
            let (present, missing) = if certificate.exists() {
                (certificate, private_key)
            } else {
                (private_key, certificate)
            };
            Err(setup(
                format!("TLS file {}", missing.display()),
                format!(
                    "does not exist, but {} does: a certificate and its key are made together \
                     (remove {} to have a new pair created, or give both by path)",
                    present.display(),
                    present.display()
                ),
            ))
        }
    }
}

/// Checks that `private_key` is readable by its owner only and is the key of `certificate`.
pub fn check_learner_files(certificate: &Path, private_key: &Path) -> Result<(), TransportError> {
    let what = || format!("TLS private key {}", private_key.display());
    let meta = std::fs::metadata(private_key).map_err(|e| setup(what(), e))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(setup(
            what(),
            format!("may be read by others (mode {mode:o}); `chmod 600` it"),
        ));
    }
    let certs = read_certificates(certificate)?;
    let key = PrivateKeyDer::from_pem_file(private_key).map_err(|e| {
        setup(
            what(),
            format!("holds no private key in PEM ({e}); expected the learner's key"),
        )
    })?;
    let signing = rustls::crypto::ring::sign::any_supported_type(&key)
        .map_err(|e| setup(what(), format!("is not a key rustls can use ({e})")))?;
    rustls::sign::CertifiedKey::new(certs, signing)
        .keys_match()
        .map_err(|e| {
            setup(
                what(),
                format!(
                    "is not the key of the certificate {} ({e}); the two must be made together",
                    certificate.display()
                ),
            )
        })
}

/// The certificates in the PEM file at `path` (at least one), for pinning or presenting.
pub fn read_certificates(path: &Path) -> Result<Vec<CertificateDer<'static>>, TransportError> {
    let what = || format!("TLS certificate {}", path.display());
    // Opened first so that a missing file says so rather than "no certificate".
    std::fs::File::open(path).map_err(|e| setup(what(), e))?;
    let certs = CertificateDer::pem_file_iter(path)
        .and_then(|iter| iter.collect::<Result<Vec<_>, _>>())
        .map_err(|e| setup(what(), format!("is not PEM ({e})")))?;
    if certs.is_empty() {
        return Err(setup(
            what(),
            "holds no certificate (expected a copy of the learner's learner-cert.pem)",
        ));
    }
    Ok(certs)
}

fn create(
    certificate: &Path,
    private_key: &Path,
    names: &[String],
) -> Result<Vec<String>, TransportError> {
    if names.is_empty() {
        return Err(setup(
            format!("TLS certificate {}", certificate.display()),
            "no name or address to make it for",
        ));
    }
    let mut params = rcgen::CertificateParams::new(names.to_vec())
        .map_err(|e| setup("the TLS certificate's names", format!("{names:?}: {e}")))?;
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "swarmrl learner");
    let key = rcgen::KeyPair::generate().map_err(|e| setup("a TLS key pair", e))?;
    let cert = params
        .self_signed(&key)
        .map_err(|e| setup("the learner's TLS certificate", e))?;
    // Each written to a temporary file and renamed: a crash leaves no half-written file, and
    // the key goes first, so a certificate never exists without its key.
    write_private(private_key, key.serialize_pem().as_bytes())?;
    write_private(certificate, cert.pem().as_bytes())?;
    Ok(names.to_vec())
}

/// Writes `bytes` to `path` (mode 0600) through a temporary file in the same directory.
fn write_private(path: &Path, bytes: &[u8]) -> Result<(), TransportError> {
    let what = || format!("TLS file {}", path.display());
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let _ = std::fs::remove_file(&tmp);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&tmp)
        .map_err(|e| setup(what(), e))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(|e| setup(what(), e))?;
    std::fs::rename(&tmp, path).map_err(|e| setup(what(), e))
}

/// The names a certificate of this host is made for: its host name, `localhost`, and every
/// address of its interfaces (IPv6 link-local ones left out: they need a zone to be used).
pub fn local_names() -> Vec<String> {
    let mut names = vec!["localhost".to_string()];
    let mut host = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it.
    if unsafe { libc::gethostname(host.as_mut_ptr().cast(), host.len()) } == 0 {
        let end = host.iter().position(|&b| b == 0).unwrap_or(host.len());
        if let Ok(name) = std::str::from_utf8(&host[..end]) {
            if !name.is_empty() {
                names.push(name.to_string());
            }
        }
    }
    names.extend(interface_addresses().iter().map(IpAddr::to_string));
    let mut seen = std::collections::HashSet::new();
    names.retain(|n| seen.insert(n.clone()));
    names
}

/// The IPv4 and IPv6 addresses of this host's interfaces (getifaddrs).
fn interface_addresses() -> Vec<IpAddr> {
    let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs writes a list it allocated into `list`, freed below.
    if unsafe { libc::getifaddrs(&mut list) } != 0 {
        return Vec::new();
    }
    let mut addresses = Vec::new();
    let mut at = list;
    while !at.is_null() {
        // SAFETY: `at` is a node of the list getifaddrs returned, not yet freed.
        let node = unsafe { &*at };
        if !node.ifa_addr.is_null() {
            // SAFETY: ifa_addr points at a sockaddr whose family says its real type.
            let family = i32::from(unsafe { (*node.ifa_addr).sa_family });
            if family == libc::AF_INET {
                // SAFETY: an AF_INET address is a sockaddr_in.
                let sin = unsafe { &*node.ifa_addr.cast::<libc::sockaddr_in>() };
                // s_addr is in network order, as are its bytes in memory.
                addresses.push(IpAddr::from(sin.sin_addr.s_addr.to_ne_bytes()));
            } else if family == libc::AF_INET6 {
                // SAFETY: an AF_INET6 address is a sockaddr_in6.
                let sin6 = unsafe { &*node.ifa_addr.cast::<libc::sockaddr_in6>() };
                let ip = std::net::Ipv6Addr::from(sin6.sin6_addr.s6_addr);
                if ip.segments()[0] & 0xffc0 != 0xfe80 {
                    addresses.push(IpAddr::V6(ip));
                }
            }
        }
        at = node.ifa_next;
    }
    // SAFETY: `list` came from getifaddrs and is freed once.
    unsafe { libc::freeifaddrs(list) };
    addresses
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("swarmrl-tls-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn mode(path: &Path) -> u32 {
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn the_pair_is_created_once_with_mode_0600_and_then_read() {
        let d = dir("create");
        let (cert, key) = (d.join(CERTIFICATE_FILE), d.join(PRIVATE_KEY_FILE));
        let names = vec!["localhost".to_string(), "10.1.2.3".to_string()];
        let created = read_or_create_learner_certificate(&cert, &key, &names).unwrap();
        assert_eq!(created, Some(names.clone()));
        assert_eq!((mode(&cert), mode(&key)), (0o600, 0o600));
        let pem = std::fs::read(&cert).unwrap();
        assert_eq!(read_certificates(&cert).unwrap().len(), 1);
        // The second time the same files are read and checked, not replaced.
        assert_eq!(
            read_or_create_learner_certificate(&cert, &key, &names).unwrap(),
            None
        );
        assert_eq!(std::fs::read(&cert).unwrap(), pem);
        assert!(!d.join(format!("{CERTIFICATE_FILE}.tmp")).exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_missing_half_an_open_key_and_a_foreign_key_are_refused_by_name() {
        let d = dir("refuse");
        let names = vec!["localhost".to_string()];
        let (cert, key) = (d.join("a.pem"), d.join("a.key"));
        read_or_create_learner_certificate(&cert, &key, &names).unwrap();
        let (other_cert, other_key) = (d.join("b.pem"), d.join("b.key"));
        read_or_create_learner_certificate(&other_cert, &other_key, &names).unwrap();

        // One of the pair alone.
        let err = read_or_create_learner_certificate(&d.join("none.pem"), &key, &names)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("none.pem") && err.contains("does not exist"),
            "{err}"
        );

        // Another certificate's key.
        let err = check_learner_files(&cert, &other_key)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("b.key") && err.contains("is not the key of the certificate"),
            "{err}"
        );

        // A key others may read.
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
        let err = check_learner_files(&cert, &key).unwrap_err().to_string();
        assert!(err.contains("a.key") && err.contains("mode 644"), "{err}");

        // A file that is no certificate, and one that does not exist.
        let junk = d.join("junk.pem");
        std::fs::write(&junk, "not a certificate\n").unwrap();
        let err = read_certificates(&junk).unwrap_err().to_string();
        assert!(
            err.contains("junk.pem") && err.contains("holds no certificate"),
            "{err}"
        );
        let err = read_certificates(&d.join("gone.pem"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("gone.pem"), "{err}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn this_hosts_names_include_localhost_and_a_loopback_address() {
        let names = local_names();
        assert_eq!(names[0], "localhost");
        assert!(names.iter().any(|n| n == "127.0.0.1"), "{names:?}");
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len(), "duplicates in {names:?}");
    }
}
