//! How a client reaches the master: the endpoint with its timeouts and keepalives, TLS, and the bearer token.
//!
//! Both `worker connect` and the `master` client subcommands (and the
//! standalone mode's in-process clients) build their channel here, so a
//! token file means the same thing and a silently dead connection is found
//! the same way everywhere.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// Largest message a client decodes (a champion genome, a run's history).
pub const MAX_CLIENT_MESSAGE_BYTES: usize = 64 << 20;

/// How long a connection attempt may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// HTTP/2 keepalive ping interval: finds a connection that died silently (a cut network).
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(5);
/// How long a keepalive ping may go unanswered before the connection is dropped.
const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(10);
/// The largest HTTP/2 frame this client accepts (SETTINGS_MAX_FRAME_SIZE),
/// which is the largest the master sends it. At HTTP/2's default of 16 KiB
/// a lease went out as one `writev` per 16 KiB frame (h2 writes one data
/// frame per flush); at 1 MiB a lease usually leaves in one frame, and the
/// master made 63% fewer socket writes with real workers
/// (`docs/performance.md` section 3, fifteenth round). The bytes, and so the
/// results, are the same; a frame is held whole before it is delivered, so
/// this also bounds what one frame can make a client buffer.
pub const MAX_FRAME_BYTES: u32 = 1 << 20;

/// Why a client could not be set up or connected.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The address is not a URL tonic accepts.
    #[error("bad master address {url}: {reason}")]
    BadUrl {
        /// The address given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A file (token, CA certificate) could not be read.
    #[error("cannot read {what} {}: {cause}", path.display())]
    Read {
        /// What the file is for.
        what: &'static str,
        /// Its path.
        path: PathBuf,
        /// The I/O error (in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// A token file that holds no usable token.
    #[error("token file {}: {problem}", path.display())]
    BadToken {
        /// Its path.
        path: PathBuf,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A token that cannot travel in an HTTP header (not visible ASCII).
    #[error("the token is not a valid header value")]
    TokenNotHeader,
    /// TLS could not be configured.
    #[error("TLS: {0}")]
    Tls(String),
    /// The master could not be reached.
    #[error("cannot connect to the master at {url}: {reason}")]
    Connect {
        /// The address.
        url: String,
        /// tonic's error and its cause.
        reason: String,
    },
}

/// Reads a bearer token file: its content without surrounding whitespace,
/// refused when empty or holding spaces or control characters (a token
/// travels in an HTTP header).
pub fn read_token(path: &Path) -> Result<String, TransportError> {
    let text = std::fs::read_to_string(path).map_err(|cause| TransportError::Read {
        what: "token file",
        path: path.to_path_buf(),
        cause,
    })?;
    let token = text.trim();
    let bad = |problem| TransportError::BadToken {
        path: path.to_path_buf(),
        problem,
    };
    if token.is_empty() {
        return Err(bad("it is empty"));
    }
    if token.chars().any(|c| c.is_control() || c == ' ') {
        return Err(bad("it holds spaces or control characters"));
    }
    Ok(token.to_string())
}

/// Adds `authorization: Bearer <token>` to every request, when there is a token.
#[derive(Debug, Clone, Default)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl Bearer {
    /// The interceptor for a token (None: adds nothing).
    pub fn new(token: Option<&str>) -> Result<Bearer, TransportError> {
        token
            .map(|t| {
                format!("Bearer {t}")
                    .parse()
                    .map_err(|_| TransportError::TokenNotHeader)
            })
            .transpose()
            .map(Bearer)
    }
}

impl Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// A master's address, TLS and token, checked once; [`Target::channel`]
/// connects (again, after a lost connection).
#[derive(Debug, Clone)]
pub struct Target {
    url: String,
    endpoint: Endpoint,
    bearer: Bearer,
}

impl Target {
    /// Checks the address, reads the CA certificate and prepares the token.
    pub fn new(
        url: &str,
        tls_ca: Option<&Path>,
        token: Option<&str>,
    ) -> Result<Target, TransportError> {
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(TransportError::BadUrl {
                url: url.to_string(),
                reason:
                    "it must start with http:// or https:// (for example http://127.0.0.1:50051)"
                        .into(),
            });
        }
        let mut endpoint =
            Endpoint::from_shared(url.to_string()).map_err(|e| TransportError::BadUrl {
                url: url.to_string(),
                reason: e.to_string(),
            })?;
        endpoint = endpoint
            .connect_timeout(CONNECT_TIMEOUT)
            .tcp_nodelay(true)
            .max_frame_size(MAX_FRAME_BYTES)
            .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
            .keep_alive_timeout(KEEPALIVE_TIMEOUT)
            .keep_alive_while_idle(true);
        if let Some(ca) = tls_ca {
            let pem = std::fs::read(ca).map_err(|cause| TransportError::Read {
                what: "--tls-ca",
                path: ca.to_path_buf(),
                cause,
            })?;
            endpoint = endpoint
                .tls_config(ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem)))
                .map_err(|e| TransportError::Tls(e.to_string()))?;
        }
        Ok(Target {
            url: url.to_string(),
            endpoint,
            bearer: Bearer::new(token)?,
        })
    }

    /// The address.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The interceptor adding this target's token.
    pub fn bearer(&self) -> Bearer {
        self.bearer.clone()
    }

    /// Connects.
    pub async fn channel(&self) -> Result<Channel, TransportError> {
        self.endpoint
            .connect()
            .await
            .map_err(|e| TransportError::Connect {
                url: self.url.clone(),
                reason: match std::error::Error::source(&e) {
                    Some(cause) => format!("{e}: {cause}"),
                    None => e.to_string(),
                },
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_file(name: &str, content: &str) -> PathBuf {
        let path =
            std::env::temp_dir().join(format!("mbh-transport-{}-{name}", std::process::id()));
        std::fs::write(&path, content).expect("write a temp file");
        path
    }

    #[test]
    fn a_token_file_holds_one_visible_token() {
        let good = temp_file("good", "  s3cr3t-token\n");
        assert_eq!(read_token(&good).unwrap(), "s3cr3t-token");
        for (name, content, problem) in [
            ("empty", " \n", "empty"),
            ("space", "two words", "spaces"),
            ("control", "tab\there", "control"),
        ] {
            let path = temp_file(name, content);
            let e = read_token(&path).unwrap_err().to_string();
            assert!(e.contains(problem) && e.contains(name), "{e}");
            let _ = std::fs::remove_file(path);
        }
        let _ = std::fs::remove_file(good);
        let missing = read_token(Path::new("/nonexistent/mbh-token")).unwrap_err();
        assert!(
            missing
                .to_string()
                .starts_with("cannot read token file /nonexistent/mbh-token: ")
        );
        // The I/O error is in the message once, not again as a source.
        assert!(std::error::Error::source(&missing).is_none());
    }

    #[test]
    fn an_address_without_a_scheme_is_refused_at_once() {
        for url in ["127.0.0.1:50051", "nope", ""] {
            let e = Target::new(url, None, None).unwrap_err().to_string();
            assert!(e.contains("http://"), "{e}");
        }
        assert!(Target::new("http://127.0.0.1:50051", None, Some("t")).is_ok());
        let e = Target::new("http://h:1", Some(Path::new("/nonexistent/ca.pem")), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cannot read --tls-ca /nonexistent/ca.pem: "),
            "{e}"
        );
        assert!(matches!(
            Target::new("http://h:1", None, Some("bad\u{e9}")),
            Err(TransportError::TokenNotHeader)
        ));
    }

    /// The client's first SETTINGS frame, as a server reads it off the
    /// socket, announces [`MAX_FRAME_BYTES`] (setting 0x5): without it the
    /// master may send frames of HTTP/2's default 16 KiB only.
    #[tokio::test]
    async fn the_client_announces_large_frames() {
        use tokio::io::AsyncReadExt;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let url = format!("http://{}", listener.local_addr().expect("address"));
        let target = Target::new(&url, None, None).expect("target");
        // The handshake never completes (nothing answers), so the
        // connection attempt runs beside the reading and is dropped after.
        let connecting = tokio::spawn(async move { target.channel().await });
        // A client that never writes fails the test instead of hanging it.
        let payload = tokio::time::timeout(Duration::from_secs(20), async {
            let (mut socket, _) = listener.accept().await.expect("accept");
            let mut preface = [0u8; 24];
            socket.read_exact(&mut preface).await.expect("preface");
            assert_eq!(&preface, b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n");
            let mut header = [0u8; 9];
            socket.read_exact(&mut header).await.expect("frame header");
            assert_eq!(header[3], 0x4, "the first frame is SETTINGS");
            let len = u32::from_be_bytes([0, header[0], header[1], header[2]]) as usize;
            let mut payload = vec![0u8; len];
            socket.read_exact(&mut payload).await.expect("settings");
            payload
        })
        .await
        .expect("the client's preface and SETTINGS within 20 s");
        let settings: Vec<(u16, u32)> = payload
            .chunks_exact(6)
            .map(|c| {
                (
                    u16::from_be_bytes([c[0], c[1]]),
                    u32::from_be_bytes([c[2], c[3], c[4], c[5]]),
                )
            })
            .collect();
        assert!(
            settings.contains(&(0x5, MAX_FRAME_BYTES)),
            "SETTINGS_MAX_FRAME_SIZE {MAX_FRAME_BYTES} not announced: {settings:?}"
        );
        connecting.abort();
    }
}
