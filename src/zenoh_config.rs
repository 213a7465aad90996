//! The Zenoh configuration the service and the ROS 2 node's rmw_zenoh transport share.

use crate::error::{Error, Result};

/// A Zenoh configuration: peer mode, the given listen and connect endpoints, multicast scouting
/// on or off. `base` (a Zenoh JSON5 configuration file) is read first when given.
pub fn zenoh_config(
    base: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
    multicast: bool,
) -> Result<zenoh::Config> {
    let mut c = match base {
        Some(f) => zenoh::Config::from_file(f)
            .map_err(|e| Error::Invalid(format!("zenoh configuration {}: {e}", f.display())))?,
        None => {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", "\"peer\"").map_err(zerr("mode"))?;
            c
        }
    };
    let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(listen))
            .map_err(zerr("listen endpoints"))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(connect))
            .map_err(zerr("connect endpoints"))?;
    }
    if !multicast {
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(zerr("scouting/multicast/enabled"))?;
    }
    Ok(c)
}

/// A Zenoh error as the crate's, naming what failed.
pub(crate) fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> Error {
    move |e| Error::Invalid(format!("zenoh {what}: {e}"))
}

/// Certificates for Zenoh's TLS links (PEM files): the authority that signs every peer allowed
/// in, and this process's own certificate and private key, shown on the links it listens on and
/// on those it opens. Peers must show a certificate too (mutual TLS): one without a certificate
/// the authority signed is refused in the handshake.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tls {
    /// The authority's certificate.
    pub root_ca: std::path::PathBuf,
    /// This process's certificate, signed by the authority.
    pub certificate: std::path::PathBuf,
    /// This process's private key (PKCS#8, PKCS#1 or SEC1 PEM).
    pub private_key: std::path::PathBuf,
}

impl Tls {
    /// Sets `c`'s TLS links to these files, with mutual authentication. Each file must be
    /// readable PEM; an error names the one that is not.
    pub fn apply(&self, c: &mut zenoh::Config) -> Result<()> {
        for (what, f, label) in [
            ("root CA", &self.root_ca, "CERTIFICATE"),
            ("certificate", &self.certificate, "CERTIFICATE"),
            ("private key", &self.private_key, "PRIVATE KEY"),
        ] {
            let text = std::fs::read_to_string(f)
                .map_err(|e| Error::Invalid(format!("TLS {what} {}: {e}", f.display())))?;
            if !text.contains("-----BEGIN ") || !text.contains(label) {
                return Err(Error::Invalid(format!(
                    "TLS {what} {}: not a PEM file holding a {label}",
                    f.display()
                )));
            }
        }
        let path = |f: &std::path::Path| serde_json::to_string(&f.to_string_lossy()).expect("str");
        let tls = "transport/link/tls";
        for (key, value) in [
            ("root_ca_certificate", path(&self.root_ca)),
            ("listen_certificate", path(&self.certificate)),
            ("listen_private_key", path(&self.private_key)),
            ("connect_certificate", path(&self.certificate)),
            ("connect_private_key", path(&self.private_key)),
            ("enable_mtls", "true".into()),
        ] {
            c.insert_json5(&format!("{tls}/{key}"), &value)
                .map_err(|e| Error::Invalid(format!("zenoh {tls}/{key}: {e}")))?;
        }
        Ok(())
    }
}

/// Who may do what on one service's keys, by the common name of the certificate each peer shows
/// over mutual TLS (Zenoh's access control; everything not allowed is denied).
///
/// - **Writers** (the robot's own sensors and the fleet's instances) may do everything under the
///   prefix: publish joint states and observations, execute motions, roll the schema back, and
///   all that readers may.
/// - **Readers** may ask the read-only queries (reach, imagine, fk, info, schema, next_looks,
///   predicted_error, versions, on the shared keys and each instance's own), follow the
///   trajectory stream
///   and see which instances are alive. What they publish is dropped, and `execute` is not
///   routed to them.
/// - **Anyone else** gets nothing: without a certificate the authority signed there is no link,
///   and a certificate whose name is on neither list matches no rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trust {
    /// This instance's certificates.
    pub tls: Tls,
    /// Common names of the certificates that may change the body.
    pub writers: Vec<String>,
    /// Common names of the certificates that may only query.
    pub readers: Vec<String>,
}

/// The queries a reader may ask: everything the service answers but `execute` and `rollback`.
pub const READ_QUERIES: [&str; 8] = [
    "reach",
    "imagine",
    "fk",
    "info",
    "schema",
    "next_looks",
    "predicted_error",
    "versions",
];

impl Trust {
    /// Sets `c`'s TLS ([`Tls::apply`]) and its access control for the keys under `prefix`. Its
    /// listen endpoints must all be `tls/`: a plain TCP listener would let unauthenticated peers
    /// in to be denied one message at a time, instead of not at all.
    pub fn apply(&self, c: &mut zenoh::Config, prefix: &str) -> Result<()> {
        let names = |who: &str, v: &[String]| -> Result<()> {
            for n in v {
                if n.is_empty() || n.len() > 256 || n.chars().any(char::is_control) {
                    return Err(Error::Invalid(format!(
                        "{who}: certificate common name {n:?} must be 1 to 256 printable \
                         characters"
                    )));
                }
            }
            Ok(())
        };
        names("writers", &self.writers)?;
        names("readers", &self.readers)?;
        if self.writers.is_empty() {
            return Err(Error::Invalid(
                "writers: name at least one certificate (the robot's) that may change the body"
                    .into(),
            ));
        }
        let listen = c
            .get_json("listen/endpoints")
            .map_err(|e| Error::Invalid(format!("zenoh listen endpoints: {e}")))?;
        let listen: serde_json::Value = serde_json::from_str(&listen)
            .map_err(|e| Error::Invalid(format!("zenoh listen endpoints {listen}: {e}")))?;
        if let Some(e) = strings(&listen)
            .into_iter()
            .find(|e| !e.starts_with("tls/"))
        {
            return Err(Error::Invalid(format!(
                "listen endpoint {e}: with trust, the service listens only on tls/ endpoints \
                 (tls/HOST:PORT)"
            )));
        }
        self.tls.apply(c)?;
        c.insert_json5("access_control", &self.access_control(prefix).to_string())
            .map_err(zerr("access_control"))
    }

    /// Zenoh's access-control section for the keys under `prefix`.
    pub fn access_control(&self, prefix: &str) -> serde_json::Value {
        use serde_json::json;
        let own = |k: &str| [format!("{prefix}/{k}"), format!("{prefix}/instances/*/{k}")];
        let read: Vec<String> = READ_QUERIES.iter().flat_map(|k| own(k)).collect();
        let mut subjects = vec![json!({"id": "writers", "cert_common_names": self.writers})];
        let mut policies = vec![
            json!({"rules": ["write", "read", "read_shown", "shown", "streamed", "followed"], "subjects": ["writers"]}),
        ];
        if !self.readers.is_empty() {
            subjects.push(json!({"id": "readers", "cert_common_names": self.readers}));
            policies.push(json!({"rules": ["read", "read_shown", "shown", "streamed", "followed"], "subjects": ["readers"]}));
        }
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": [
                {
                    "id": "write",
                    "messages": ["put", "delete", "declare_subscriber", "query", "reply",
                                 "declare_queryable", "liveliness_token",
                                 "declare_liveliness_subscriber", "liveliness_query"],
                    "flows": ["ingress", "egress"],
                    "permission": "allow",
                    "key_exprs": [format!("{prefix}/**")],
                },
                {
                    "id": "read",
                    "messages": ["query"],
                    "flows": ["ingress"],
                    "permission": "allow",
                    "key_exprs": read.clone(),
                },
                {
                    "id": "read_shown",
                    "messages": ["declare_queryable"],
                    "flows": ["egress"],
                    "permission": "allow",
                    "key_exprs": read,
                },
                {
                    "id": "shown",
                    "messages": ["reply", "liveliness_token"],
                    "flows": ["egress"],
                    "permission": "allow",
                    "key_exprs": [format!("{prefix}/**")],
                },
                {
                    "id": "streamed",
                    "messages": ["put"],
                    "flows": ["egress"],
                    "permission": "allow",
                    "key_exprs": [format!("{prefix}/trajectory")],
                },
                {
                    "id": "followed",
                    "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                                 "liveliness_query"],
                    "flows": ["ingress"],
                    "permission": "allow",
                    "key_exprs": [format!("{prefix}/**")],
                },
            ],
            "subjects": subjects,
            "policies": policies,
        })
    }
}

/// Every string in a JSON value (a list of endpoints, or one list per mode).
fn strings(v: &serde_json::Value) -> Vec<String> {
    match v {
        serde_json::Value::String(s) => vec![s.clone()],
        serde_json::Value::Array(a) => a.iter().flat_map(strings).collect(),
        serde_json::Value::Object(o) => o.values().flat_map(strings).collect(),
        _ => Vec::new(),
    }
}
