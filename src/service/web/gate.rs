//! Who may use the live page: the `Host` and `Origin` a request must name.

#[allow(unused_imports)]
use super::*;

/// An origin as compared: scheme, host and port (the scheme's default when not given), or
/// `null`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum Origin {
    Null,
    Site {
        scheme: String,
        host: String,
        port: u16,
    },
}

impl Origin {
    pub(super) fn parse(text: &str) -> Option<Origin> {
        let t = text.trim().to_ascii_lowercase();
        if t == "null" {
            return Some(Origin::Null);
        }
        let (scheme, rest) = t.split_once("://")?;
        let default = match scheme {
            "http" => 80,
            "https" => 443,
            _ => return None,
        };
        let rest = rest.strip_suffix('/').unwrap_or(rest);
        let (host, port) = split_host(rest)?;
        Some(Origin::Site {
            scheme: scheme.to_string(),
            host,
            port: port.unwrap_or(default),
        })
    }
}

/// `host[:port]` (an IPv6 address in brackets) as a lower-case host and its port; `None` when
/// it is not that.
pub(super) fn split_host(text: &str) -> Option<(String, Option<u16>)> {
    let t = text.to_ascii_lowercase();
    let (host, port) = if let Some(v6) = t.strip_prefix('[') {
        let (addr, after) = v6.split_once(']')?;
        addr.parse::<std::net::Ipv6Addr>().ok()?;
        let port = match after {
            "" => None,
            p => Some(p.strip_prefix(':')?),
        };
        (format!("[{addr}]"), port)
    } else {
        match t.rsplit_once(':') {
            Some((h, p)) => (h.to_string(), Some(p)),
            None => (t.clone(), None),
        }
    };
    let ok = |c: char| c.is_ascii_alphanumeric() || "-._".contains(c);
    if host.is_empty() || !(host.starts_with('[') || host.chars().all(ok)) {
        return None;
    }
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    Some((host, port))
}

/// Who may use the server: checked before anything is served.
pub(super) struct Gate {
    pub(super) origins: Vec<Origin>,
    /// Allowed names, with the port when one was given.
    pub(super) hosts: Vec<(String, Option<u16>)>,
}

impl Gate {
    pub(super) fn new(cfg: &WebConfig) -> Result<Gate> {
        let origins = cfg
            .allow_origins
            .iter()
            .map(|o| {
                Origin::parse(o).ok_or_else(|| {
                    Error::Invalid(format!(
                        "--web-allow-origin '{}': give scheme://host[:port] (http or https, no \
                         path) or null",
                        clip(o)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        let hosts = cfg
            .allow_hosts
            .iter()
            .map(|h| {
                split_host(h.trim()).ok_or_else(|| {
                    Error::Invalid(format!(
                        "--web-allow-host '{}': give a host name or address, with :port or not",
                        clip(h)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(Gate { origins, hosts })
    }

    /// Whether `host` (the request's `Host`) names this server, reached at `local`.
    pub(super) fn host_ok(&self, host: &str, local: SocketAddr) -> bool {
        let Some((name, port)) = split_host(host.trim()) else {
            return false;
        };
        if self
            .hosts
            .iter()
            .any(|(n, p)| *n == name && (p.is_none() || *p == port))
        {
            return true;
        }
        if port.unwrap_or(80) != local.port() {
            return false;
        }
        let ip = name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>();
        match ip {
            Ok(ip) => {
                let localhost = [
                    IpAddr::from([127, 0, 0, 1]),
                    IpAddr::from([0u16, 0, 0, 0, 0, 0, 0, 1]),
                ];
                ip == local.ip() || (local.ip().is_loopback() && localhost.contains(&ip))
            }
            Err(_) => local.ip().is_loopback() && name == "localhost",
        }
    }

    /// Whether a request with this `Origin` and (already checked) `Host` may be answered.
    pub(super) fn origin_ok(&self, origin: &str, host: &str) -> bool {
        let Some(o) = Origin::parse(origin) else {
            return false;
        };
        if self.origins.contains(&o) {
            return true;
        }
        match (&o, split_host(host.trim())) {
            (Origin::Site { scheme, host, port }, Some((h, p))) => {
                scheme == "http" && *host == h && *port == p.unwrap_or(80)
            }
            _ => false,
        }
    }
}
