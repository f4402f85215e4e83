//! A small HTTP/1.1 client over a tokio `TcpStream`, for the tests of the server's HTTP
//! listener: one request per fresh connection (`Connection: close`), the status, headers and
//! (de-chunked) body of the answer, and an open `text/event-stream` read event by event.
//! Every wait is bounded by [`within`].

use super::server::within;
use std::net::SocketAddr;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// An answer: its status, its headers in the order sent, and its body (de-chunked, UTF-8).
pub struct Resp {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: String,
}

impl Resp {
    /// The first header `name` (case-insensitive).
    pub fn header(&self, name: &str) -> Option<&str> {
        header(&self.headers, name)
    }

    /// The body as JSON; panics with the body when it is not.
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}), status {}: {}", self.status, self.body))
    }

    /// Asserts an RFC 9457 problem with `status` (and `field`, if given); returns its body.
    pub fn problem(&self, status: u16, field: Option<&str>) -> serde_json::Value {
        assert_eq!(self.status, status, "{}", self.body);
        assert_eq!(
            self.header("content-type"),
            Some("application/problem+json"),
            "{}",
            self.body
        );
        let p = self.json();
        assert_eq!(p["status"], status, "{p}");
        for k in ["type", "title", "detail"] {
            assert!(p[k].as_str().is_some_and(|s| !s.is_empty()), "{k}: {p}");
        }
        assert!(p["type"]
            .as_str()
            .unwrap()
            .starts_with("urn:agdrp:problem:"));
        if let Some(f) = field {
            assert_eq!(p["field"], f, "{p}");
        }
        p
    }
}

fn header<'a>(headers: &'a [(String, String)], name: &str) -> Option<&'a str> {
    headers
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(name))
        .map(|(_, v)| v.as_str())
}

fn is_chunked(headers: &[(String, String)]) -> bool {
    header(headers, "transfer-encoding").is_some_and(|v| v.eq_ignore_ascii_case("chunked"))
}

/// The status and headers of a response head (the status line and header lines).
fn parse_head(head: &str) -> (u16, Vec<(String, String)>) {
    let mut lines = head.lines();
    let status = lines
        .next()
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {head:?}"));
    let headers = lines
        .filter_map(|l| {
            let (k, v) = l.split_once(':')?;
            Some((k.trim().to_owned(), v.trim().to_owned()))
        })
        .collect();
    (status, headers)
}

/// A chunked body, decoded (up to its last chunk, or as far as it goes).
fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(nl) = raw.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let size_line = std::str::from_utf8(&raw[..nl]).expect("an ASCII chunk size");
        let size = usize::from_str_radix(size_line.split(';').next().unwrap().trim(), 16)
            .unwrap_or_else(|e| panic!("chunk size {size_line:?}: {e}"));
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&raw[nl + 2..nl + 2 + size]);
        raw = &raw[(nl + 2 + size + 2).min(raw.len())..];
    }
}

/// `METHOD path` with `headers` and, if given, `body` (with its `Content-Length`), over a
/// fresh connection; the whole answer.
pub async fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> Resp {
    within(async {
        let mut s = TcpStream::connect(addr)
            .await
            .unwrap_or_else(|e| panic!("connecting to {addr}: {e}"));
        let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
        for (k, v) in headers {
            req.push_str(&format!("{k}: {v}\r\n"));
        }
        if let Some(body) = body {
            req.push_str(&format!("Content-Length: {}\r\n\r\n{body}", body.len()));
        } else {
            req.push_str("\r\n");
        }
        s.write_all(req.as_bytes()).await.unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).await.unwrap();
        let split = raw
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .unwrap_or_else(|| panic!("{method} {path}: an incomplete response"));
        let head = String::from_utf8(raw[..split].to_vec()).expect("a UTF-8 head");
        let (status, headers) = parse_head(&head);
        let mut body = raw[split + 4..].to_vec();
        if is_chunked(&headers) {
            body = dechunk(&body);
        }
        Resp {
            status,
            headers,
            body: String::from_utf8(body).expect("a UTF-8 body"),
        }
    })
    .await
}

/// `GET path`.
pub async fn get(addr: SocketAddr, path: &str) -> Resp {
    request(addr, "GET", path, &[], None).await
}

/// `GET path`'s JSON body; it must answer 200.
pub async fn get_json(addr: SocketAddr, path: &str) -> serde_json::Value {
    let r = get(addr, path).await;
    assert_eq!(r.status, 200, "GET {path}: {}", r.body);
    serde_json::from_str(&r.body)
        .unwrap_or_else(|e| panic!("GET {path}: not JSON ({e}): {}", r.body))
}

/// An open `GET` of a `text/event-stream`, read one server-sent event at a time.
pub struct EventStream {
    reader: BufReader<TcpStream>,
    chunked: bool,
    pending: String,
}

impl EventStream {
    /// Opens `GET path` with `Accept: text/event-stream`; it must answer 200 with that type.
    pub async fn open(addr: SocketAddr, path: &str) -> EventStream {
        let mut s = within(TcpStream::connect(addr))
            .await
            .unwrap_or_else(|e| panic!("connecting to {addr}: {e}"));
        let req =
            format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n");
        within(s.write_all(req.as_bytes())).await.unwrap();
        let mut reader = BufReader::new(s);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            within(reader.read_line(&mut line)).await.unwrap();
            if line == "\r\n" || line.is_empty() {
                break;
            }
            head.push_str(&line);
        }
        let (status, headers) = parse_head(&head);
        assert_eq!(status, 200, "{head}");
        assert_eq!(
            header(&headers, "content-type"),
            Some("text/event-stream"),
            "{head}"
        );
        EventStream {
            reader,
            chunked: is_chunked(&headers),
            pending: String::new(),
        }
    }

    /// The next piece of the body; `None` at its end.
    async fn more(&mut self) -> Option<String> {
        if !self.chunked {
            let mut buf = vec![0; 8192];
            let n = within(self.reader.read(&mut buf)).await.ok()?;
            return (n > 0).then(|| String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        let mut size = String::new();
        if within(self.reader.read_line(&mut size)).await.ok()? == 0 {
            return None;
        }
        let n = usize::from_str_radix(size.split(';').next()?.trim(), 16).ok()?;
        if n == 0 {
            return None;
        }
        let mut buf = vec![0; n + 2];
        within(self.reader.read_exact(&mut buf)).await.ok()?;
        buf.truncate(n);
        Some(String::from_utf8(buf).expect("a UTF-8 event"))
    }

    /// The `data` of the next event named `name`, as JSON (other events and comments are
    /// skipped); `None` when the stream ends.
    pub async fn next(&mut self, name: &str) -> Option<serde_json::Value> {
        let wanted = format!("event: {name}");
        loop {
            while let Some(end) = self.pending.find("\n\n") {
                let event: String = self.pending.drain(..end + 2).collect();
                if !event.lines().any(|l| l == wanted) {
                    continue;
                }
                let data: String = event
                    .lines()
                    .filter_map(|l| l.strip_prefix("data: "))
                    .collect();
                return Some(
                    serde_json::from_str(&data)
                        .unwrap_or_else(|e| panic!("event {name}: not JSON ({e}): {data}")),
                );
            }
            let more = self.more().await?;
            self.pending.push_str(&more);
        }
    }
}
