//! HTTP/1.1 on the wire, one request per connection: the request read and
//! parsed (`httparse`), its body read by its `Content-Length` up to a
//! limit, and the response written with its length and `Connection:
//! close`. The daemon owns each connection's socket, so it sets its
//! timeouts and closes it when it is done (an event stream's included);
//! a browser opens a new connection per request, which costs it nothing on
//! a LAN.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};

/// The longest request head read (request line and headers).
const MAX_HEAD: usize = 16 * 1024;
/// Headers a request may carry.
const MAX_HEADERS: usize = 64;

/// A request as read.
pub struct Request {
    /// `GET`, `POST`, …
    pub method: String,
    /// The target as sent (path and query).
    pub url: String,
    /// Every header, as sent.
    pub headers: Vec<(String, String)>,
    /// Who sent it.
    pub peer: Option<SocketAddr>,
    /// Its body (empty without one).
    pub body: Vec<u8>,
}

impl Request {
    /// A header's value (the first of that name, any case).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// The path, without the query.
    pub fn path(&self) -> &str {
        self.url.split('?').next().unwrap_or("")
    }
}

/// Why no request could be read.
#[derive(Debug)]
pub enum ReadError {
    /// The connection closed, timed out or failed: nothing to answer.
    Gone,
    /// Not HTTP/1.x as this server reads it: answer 400 with the reason.
    Bad(String),
    /// A body over the limit (`Content-Length` says so): answer 413.
    TooLarge(usize),
}

/// Reads one request from `stream`; a body of more than `limit` bytes is
/// refused before it is read.
pub fn read_request(stream: &TcpStream, limit: usize) -> Result<Request, ReadError> {
    let mut r = BufReader::new(stream);
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        let n = r
            .by_ref()
            .take((MAX_HEAD - head.len()) as u64)
            .read_until(b'\n', &mut head)
            .map_err(|_| ReadError::Gone)?;
        if n == 0 {
            return Err(if head.len() >= MAX_HEAD {
                ReadError::Bad(format!("request head over {MAX_HEAD} bytes"))
            } else {
                ReadError::Gone
            });
        }
    }
    let mut slots = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut parsed = httparse::Request::new(&mut slots);
    match parsed.parse(&head) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => return Err(ReadError::Bad("an incomplete request head".into())),
        Err(e) => return Err(ReadError::Bad(format!("not an HTTP request: {e}"))),
    }
    let headers: Vec<(String, String)> = parsed
        .headers
        .iter()
        .map(|h| (h.name.to_string(), String::from_utf8_lossy(h.value).into_owned()))
        .collect();
    let mut req = Request {
        method: parsed.method.unwrap_or("").to_string(),
        url: parsed.path.unwrap_or("").to_string(),
        headers,
        peer: stream.peer_addr().ok(),
        body: Vec::new(),
    };
    if req.header("Transfer-Encoding").is_some() {
        return Err(ReadError::Bad("a chunked body: send Content-Length".into()));
    }
    let length = match req.header("Content-Length") {
        None => 0,
        Some(v) => v
            .trim()
            .parse::<usize>()
            .map_err(|_| ReadError::Bad(format!("Content-Length {v:?} is not a number")))?,
    };
    if length > limit {
        return Err(ReadError::TooLarge(limit));
    }
    req.body.resize(length, 0);
    r.read_exact(&mut req.body).map_err(|_| ReadError::Gone)?;
    Ok(req)
}

/// A response's body.
pub enum Body {
    /// Bytes in memory.
    Bytes(Vec<u8>),
    /// A file, of this length.
    File(std::fs::File, u64),
}

/// A response to write.
pub struct Response {
    /// Its status code.
    pub status: u16,
    headers: Vec<(String, String)>,
    body: Body,
}

impl Response {
    /// `body` with its media type.
    pub fn bytes(status: u16, content_type: &str, body: Vec<u8>) -> Response {
        Response {
            status,
            headers: vec![("Content-Type".into(), content_type.into())],
            body: Body::Bytes(body),
        }
    }

    /// No body.
    pub fn empty(status: u16) -> Response {
        Response {
            status,
            headers: Vec::new(),
            body: Body::Bytes(Vec::new()),
        }
    }

    /// A file's contents.
    pub fn file(file: std::fs::File, content_type: &str) -> std::io::Result<Response> {
        let len = file.metadata()?.len();
        Ok(Response {
            status: 200,
            headers: vec![("Content-Type".into(), content_type.into())],
            body: Body::File(file, len),
        })
    }

    /// The same with one more header.
    pub fn with_header(mut self, name: &str, value: &str) -> Response {
        self.headers.push((name.into(), value.into()));
        self
    }

    /// Writes it on `w`, with its length and `Connection: close`.
    pub fn write_to(self, w: &mut impl Write) -> std::io::Result<()> {
        let len = match &self.body {
            Body::Bytes(b) => b.len() as u64,
            Body::File(_, n) => *n,
        };
        let mut head = format!(
            "HTTP/1.1 {} {}\r\nContent-Length: {len}\r\nConnection: close\r\n",
            self.status,
            reason(self.status)
        );
        for (k, v) in &self.headers {
            head += &format!("{k}: {v}\r\n");
        }
        head += "\r\n";
        w.write_all(head.as_bytes())?;
        match self.body {
            Body::Bytes(b) => w.write_all(&b)?,
            Body::File(f, n) => {
                let copied = std::io::copy(&mut f.take(n), w)?;
                if copied != n {
                    return Err(std::io::Error::other("the file shrank while it was sent"));
                }
            }
        }
        w.flush()
    }
}

/// The reason phrase of the codes this server sends.
fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        204 => "No Content",
        303 => "See Other",
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        413 => "Content Too Large",
        429 => "Too Many Requests",
        503 => "Service Unavailable",
        _ => "Status",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    /// Sends `raw` to a fresh connection and reads it on the other end.
    fn read(raw: &[u8], limit: usize) -> Result<Request, ReadError> {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let mut c = TcpStream::connect(l.local_addr().unwrap()).unwrap();
        c.write_all(raw).unwrap();
        c.shutdown(std::net::Shutdown::Write).unwrap();
        let (s, _) = l.accept().unwrap();
        read_request(&s, limit)
    }

    #[test]
    fn a_request_is_read_with_its_headers_and_body() {
        let r = read(
            b"POST /api?x=1 HTTP/1.1\r\nHost: a\r\ncontent-length: 5\r\n\r\nhello",
            100,
        )
        .unwrap();
        assert_eq!(
            (r.method.as_str(), r.url.as_str(), r.path()),
            ("POST", "/api?x=1", "/api")
        );
        assert_eq!(r.header("Content-Length"), Some("5"));
        assert_eq!(r.header("HOST"), Some("a"));
        assert_eq!(r.body, b"hello");
    }

    #[test]
    fn bad_requests_are_refused_with_a_reason() {
        assert!(matches!(
            read(b"POST / HTTP/1.1\r\nContent-Length: 101\r\n\r\n", 100),
            Err(ReadError::TooLarge(100))
        ));
        for raw in [
            &b"NOT HTTP\r\n\r\n"[..],
            b"GET / HTTP/1.1\r\nContent-Length: lots\r\n\r\n",
            b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n",
        ] {
            assert!(
                matches!(read(raw, 100), Err(ReadError::Bad(_))),
                "{}",
                String::from_utf8_lossy(raw)
            );
        }
        let huge = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "y".repeat(MAX_HEAD));
        assert!(matches!(read(huge.as_bytes(), 100), Err(ReadError::Bad(_))));
        assert!(matches!(read(b"GET / HTTP/1.1\r\nHost:", 100), Err(ReadError::Gone)));
        assert!(matches!(
            read(b"POST / HTTP/1.1\r\nContent-Length: 9\r\n\r\nshort", 100),
            Err(ReadError::Gone)
        ));
    }

    #[test]
    fn a_response_carries_its_length_and_closes() {
        let mut out = Vec::new();
        Response::bytes(200, "text/plain", b"hi".to_vec())
            .with_header("X-A", "1")
            .write_to(&mut out)
            .unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.starts_with("HTTP/1.1 200 OK\r\n"), "{text}");
        assert!(text.contains("Content-Length: 2\r\n") && text.contains("Connection: close\r\n"));
        assert!(text.contains("X-A: 1\r\n") && text.ends_with("\r\n\r\nhi"), "{text}");
    }
}
