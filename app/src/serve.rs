//! `hpano serve [--port P] [--dir D]`: serves the browser build of the viewer (`scripts/web` writes it to
//! `target/web/`) on localhost. A static file server over `std::net`: GET and HEAD of files under the
//! folder, with the MIME types a browser needs (`application/wasm` for streaming compilation), nothing
//! outside the folder, one thread per connection.

use std::io::{BufRead as _, BufReader, ErrorKind, Write as _};
use std::net::{TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};

use anyhow::Context as _;

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Port on 127.0.0.1 (0: any free one; the address is printed).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// The built page (index.html, the wasm bundle, the sample walk).
    #[arg(long, default_value = "target/web")]
    pub dir: PathBuf,
    /// Also listen on every interface, not only on loopback.
    #[arg(long)]
    pub public: bool,
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let index = args.dir.join("index.html");
    anyhow::ensure!(
        index.is_file(),
        "{} is missing: build the page first with `bash scripts/web` (or pass --dir)",
        index.display()
    );
    let host = if args.public { "0.0.0.0" } else { "127.0.0.1" };
    let listener =
        TcpListener::bind((host, args.port)).with_context(|| format!("listening on {host}:{}", args.port))?;
    let address = listener.local_addr()?;
    println!("serving {} on http://127.0.0.1:{}/ (ctrl-c stops)", args.dir.display(), address.port());
    let root = args.dir.canonicalize().with_context(|| format!("{}", args.dir.display()))?;
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let root = root.clone();
        std::thread::spawn(move || {
            // A browser that drops a connection it no longer needs is no error of ours.
            match answer(stream, &root) {
                Err(err) if !matches!(err.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset) => {
                    eprintln!("serve: {err}")
                }
                _ => {}
            }
        });
    }
    Ok(())
}

/// The file under `root` that a request path names; `None` for anything that climbs out of it.
fn resolve(root: &Path, target: &str) -> Option<PathBuf> {
    let path = target.split(['?', '#']).next().unwrap_or("");
    let path = percent_decode(path)?;
    let mut out = root.to_path_buf();
    for component in Path::new(path.trim_start_matches('/')).components() {
        match component {
            Component::Normal(part) => out.push(part),
            Component::CurDir => {}
            _ => return None,
        }
    }
    if out.is_dir() {
        out.push("index.html");
    }
    Some(out)
}

fn percent_decode(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut k = 0;
    while k < bytes.len() {
        if bytes[k] == b'%' {
            let hex = std::str::from_utf8(bytes.get(k + 1..k + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            k += 3;
        } else {
            out.push(bytes[k]);
            k += 1;
        }
    }
    String::from_utf8(out).ok()
}

fn mime(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" => "text/javascript; charset=utf-8",
        "wasm" => "application/wasm",
        "json" => "application/json",
        "png" => "image/png",
        "css" => "text/css; charset=utf-8",
        _ => "application/octet-stream",
    }
}

fn answer(stream: TcpStream, root: &Path) -> std::io::Result<()> {
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut request = String::new();
    reader.read_line(&mut request)?;
    // The headers are not needed; read them so the client sees its request consumed.
    let mut line = String::new();
    while reader.read_line(&mut line)? > 2 {
        line.clear();
    }
    let mut parts = request.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let mut stream = stream;
    if method != "GET" && method != "HEAD" {
        return reply(&mut stream, "405 Method Not Allowed", "text/plain", b"GET or HEAD only\n", true);
    }
    let body = resolve(root, target).and_then(|path| std::fs::read(&path).ok().map(|bytes| (path, bytes)));
    match body {
        Some((path, bytes)) => reply(&mut stream, "200 OK", mime(&path), &bytes, method == "GET"),
        None => reply(&mut stream, "404 Not Found", "text/plain", b"not found\n", method == "GET"),
    }
}

fn reply(
    stream: &mut TcpStream,
    status: &str,
    mime: &str,
    body: &[u8],
    with_body: bool,
) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {mime}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\n\
         Connection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes())?;
    if with_body {
        stream.write_all(body)?;
    }
    stream.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_paths_stay_inside_the_folder() {
        let root = Path::new("/srv/web");
        assert_eq!(resolve(root, "/hpano_bg.wasm?v=1"), Some(root.join("hpano_bg.wasm")));
        assert_eq!(resolve(root, "/a%20b.mcap"), Some(root.join("a b.mcap")));
        assert_eq!(resolve(root, "/../etc/passwd"), None);
        assert_eq!(resolve(root, "/x/%2e%2e/%2e%2e/etc"), None);
        assert_eq!(resolve(root, "/%zz"), None);
        assert_eq!(mime(Path::new("a.wasm")), "application/wasm");
    }

    #[test]
    fn serves_files_and_refuses_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("index.html"), "<p>hi</p>").unwrap();
        let listener = TcpListener::bind(("127.0.0.1", 0)).unwrap();
        let port = listener.local_addr().unwrap().port();
        let root = dir.path().to_path_buf();
        std::thread::spawn(move || {
            for stream in listener.incoming().take(2) {
                answer(stream.unwrap(), &root).unwrap();
            }
        });
        let get = |path: &str| {
            let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
            write!(stream, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
            let mut text = String::new();
            std::io::Read::read_to_string(&mut stream, &mut text).unwrap();
            text
        };
        let page = get("/");
        assert!(page.starts_with("HTTP/1.1 200 OK\r\n"), "{page}");
        assert!(page.contains("Content-Type: text/html") && page.ends_with("<p>hi</p>"), "{page}");
        assert!(get("/../secret").starts_with("HTTP/1.1 404"));
    }
}
