//! The `[http]` section: how `strapcal serve` admits, bounds and authorises requests.
//!
//! Defaults suit a station served on loopback: only loopback host names are accepted in
//! `Host` and `Origin` (a DNS-rebinding page cannot read the station's data), anonymous
//! clients may read the lookup API, and every limit is set so that overload is answered
//! `503` + `Retry-After` instead of queueing without bound. See `docs/http.md`.

use serde::{Deserialize, Serialize};

/// The HTTP server's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Host names (without port) accepted in the `Host` header and in `Origin`. Empty = the
    /// loopback names `localhost`, `127.0.0.1` and `[::1]` only.
    pub allowed_hosts: Vec<String>,
    /// May a client that has not logged in read the lookup API and the pages? Unset: yes on
    /// a loopback listen address, no otherwise.
    pub anonymous_read: Option<bool>,
    /// Cookies carry `Secure` (set when the station is served behind a TLS proxy).
    pub behind_tls: bool,
    /// Open connections at most; a connection beyond it is closed at once.
    pub max_connections: usize,
    /// Requests being handled at once at most; beyond it a request is answered `503`.
    pub max_in_flight: usize,
    /// Connections of the read pool (the writer has its own pool).
    pub read_connections: u32,
    /// Longest time a request may take, headers read to response started, ms.
    pub request_timeout_ms: u64,
    /// Longest time a connection may wait for a request's complete headers, ms: a slow
    /// client is cut off after it, and so is an idle keep-alive connection (the same timer
    /// runs while a connection waits for its next request).
    pub header_read_timeout_ms: u64,
}

impl Default for HttpConfig {
    fn default() -> Self {
        Self {
            allowed_hosts: Vec::new(),
            anonymous_read: None,
            behind_tls: false,
            max_connections: 4096,
            max_in_flight: 64,
            read_connections: 4,
            request_timeout_ms: 10_000,
            header_read_timeout_ms: 5_000,
        }
    }
}

impl HttpConfig {
    /// Checks the section: positive limits and timeouts, host names without scheme or port.
    pub fn validate(&self) -> anyhow::Result<()> {
        for (name, value) in [
            ("http.max_connections", self.max_connections as u64),
            ("http.max_in_flight", self.max_in_flight as u64),
            ("http.read_connections", u64::from(self.read_connections)),
            ("http.request_timeout_ms", self.request_timeout_ms),
            ("http.header_read_timeout_ms", self.header_read_timeout_ms),
        ] {
            if value == 0 {
                anyhow::bail!("{name} must be > 0");
            }
        }
        for host in &self.allowed_hosts {
            if host.is_empty() || host.contains(['/', ' ']) || host.contains("://") {
                anyhow::bail!(
                    "http.allowed_hosts entry {host:?} must be a bare host name (no scheme, path or port)"
                );
            }
        }
        Ok(())
    }

    /// The accepted host names, lower case (the loopback names when none are configured).
    pub fn hosts(&self) -> Vec<String> {
        if self.allowed_hosts.is_empty() {
            ["localhost", "127.0.0.1", "[::1]"]
                .map(str::to_owned)
                .to_vec()
        } else {
            self.allowed_hosts
                .iter()
                .map(|h| h.to_ascii_lowercase())
                .collect()
        }
    }
}
