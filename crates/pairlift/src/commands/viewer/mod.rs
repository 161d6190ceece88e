//! `pairlift view`: a local web page to browse a run's samples in 3D, play back a chain, see
//! each sample's nearest 2D annotations, and restart sampling from any sample (sec. 5.3).

mod data;
mod http;
mod restart;

use anyhow::{Context, Result};
use http::{App, Reply};
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// Browse a run folder's samples in 3D in your web browser and restart sampling from any sample.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift demo --out pairlift-demo && pairlift view pairlift-demo/run
  pairlift view run1 --port 0        # any free port; the URL is printed

The server listens on 127.0.0.1 only. Restarts are saved as RUN_DIR/restarts/NNN/, run folders
whose run.json names the parent run, row, chain and step. See docs/viewer.md.")]
pub struct Args {
    /// The run folder (as `pairlift sample --out` or `pairlift demo` writes it).
    run: PathBuf,
    /// Port on 127.0.0.1 (0: any free port).
    #[arg(long, default_value_t = 8717)]
    port: u16,
}

/// Request-handling threads (the server's other threads are tiny_http's own).
const WORKERS: usize = 4;

/// A running viewer: its address, its request threads and its state.
pub struct Viewer {
    addr: SocketAddr,
    server: Arc<tiny_http::Server>,
    workers: Vec<JoinHandle<()>>,
    app: Arc<App>,
}

impl Viewer {
    /// Binds 127.0.0.1:`port` and starts serving `dir`.
    pub fn start(dir: PathBuf, port: u16) -> Result<Viewer> {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, port)).with_context(|| {
            format!("listening on 127.0.0.1:{port} (is another viewer there? try --port 0)")
        })?;
        let addr = listener.local_addr()?;
        let server = Arc::new(
            tiny_http::Server::from_listener(listener, None)
                .map_err(|e| anyhow::anyhow!("starting the server: {e}"))?,
        );
        let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
        let app = Arc::new(App {
            sources: data::Sources::new(dir),
            restarts: restart::Restarts::default(),
        });
        let workers = (0..WORKERS)
            .map(|k| {
                let (server, app) = (server.clone(), app.clone());
                std::thread::Builder::new()
                    .name(format!("view-{k}"))
                    .spawn(move || serve(&server, &app, addr.port()))
            })
            .collect::<std::io::Result<Vec<_>>>()
            .context("starting the request threads")?;
        Ok(Viewer {
            addr,
            server,
            workers,
            app,
        })
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Stops serving: joins the request threads, stops a running restart.
    pub fn shutdown(self) {
        for _ in 0..self.workers.len() {
            self.server.unblock();
        }
        for w in self.workers {
            let _ = w.join();
        }
        self.app.restarts.stop_all();
    }
}

fn header(name: &str, value: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("a valid header")
}

/// Whether a Host or Origin value names this server (guards against DNS rebinding and against
/// other sites' pages posting restarts).
fn ours(value: &str, port: u16) -> bool {
    let v = value.trim_start_matches("http://");
    v == format!("127.0.0.1:{port}") || v == format!("localhost:{port}")
}

fn serve(server: &tiny_http::Server, app: &App, port: u16) {
    while let Ok(req) = server.recv() {
        let method = req.method().as_str().to_string();
        let get = |n: &'static str| {
            req.headers()
                .iter()
                .find(|h| h.field.equiv(n))
                .map(|h| h.value.as_str().to_string())
        };
        let reply = if get("Host").is_some_and(|h| !ours(&h, port)) {
            Reply {
                status: 403,
                content_type: "text/plain; charset=utf-8",
                body: b"this server answers only to 127.0.0.1 and localhost\n".to_vec(),
                attachment: None,
            }
        } else if method != "GET"
            && method != "HEAD"
            && get("Origin").is_some_and(|o| !ours(&o, port))
        {
            Reply {
                status: 403,
                content_type: "text/plain; charset=utf-8",
                body: b"cross-origin requests are refused\n".to_vec(),
                attachment: None,
            }
        } else {
            // A panic in a handler answers 500 and leaves the server running.
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                app.handle(&method, req.url())
            }))
            .unwrap_or_else(|_| Reply {
                status: 500,
                content_type: "application/json; charset=utf-8",
                body: br#"{"error":"internal error (see the server's log)"}"#.to_vec(),
                attachment: None,
            })
        };
        // Bodies are whole in memory: always a Content-Length, never chunked.
        let mut resp = tiny_http::Response::from_data(reply.body)
            .with_chunked_threshold(usize::MAX)
            .with_status_code(reply.status)
            .with_header(header("Content-Type", reply.content_type))
            .with_header(header("Cache-Control", "no-store"))
            .with_header(header("X-Content-Type-Options", "nosniff"))
            .with_header(header("Referrer-Policy", "no-referrer"))
            .with_header(header("X-Frame-Options", "DENY"))
            .with_header(header(
                "Content-Security-Policy",
                "default-src 'self'; img-src 'self' data:; object-src 'none'; frame-ancestors 'none'",
            ));
        if let Some(name) = reply.attachment {
            resp = resp.with_header(header(
                "Content-Disposition",
                &format!("attachment; filename=\"{name}\""),
            ));
        }
        // A client that went away is not the server's problem.
        let _ = req.respond(resp);
    }
}

/// Runs `pairlift view` until Ctrl-C (or SIGTERM), then stops a running restart cleanly.
pub fn run(a: Args) -> Result<()> {
    // A folder that is no run folder at all (missing, or without run.json) is refused at once;
    // one whose files are damaged or still being written is served, with its error on the page.
    if !a.run.join("run.json").is_file() {
        let sources = data::Sources::new(std::fs::canonicalize(&a.run).unwrap_or(a.run.clone()));
        if let Err(e) = sources.get(0) {
            anyhow::bail!(
                "{}: not a run folder ({e:#}); give a folder written by `pairlift sample`",
                a.run.display()
            );
        }
    }
    let viewer = Viewer::start(a.run.clone(), a.port)?;
    println!(
        "pairlift view: {} (run folder {}; Ctrl-C to stop)",
        viewer.url(),
        viewer.app.sources.root().display()
    );
    std::io::stdout().flush().ok();
    if let Err(e) = viewer.app.sources.get(0) {
        eprintln!("pairlift view: warning: the page will show this error: {e:#}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let t = std::thread::current();
        ctrlc::set_handler(move || {
            stop.store(true, Ordering::SeqCst);
            t.unpark();
        })
        .context("installing the Ctrl-C handler")?;
    }
    while !stop.load(Ordering::SeqCst) {
        std::thread::park();
    }
    eprintln!("pairlift view: stopping");
    viewer.shutdown();
    Ok(())
}
