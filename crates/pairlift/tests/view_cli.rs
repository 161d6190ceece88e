//! `pairlift view` as a user runs it: the binary serving a demo run folder on a free loopback
//! port, spoken to over raw TCP (so paths reach the server exactly as written).

use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_pairlift");

/// A fresh path under this test run's own temporary folder.
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join(format!("pairlift-view-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A fresh demo (2 chains x 200 steps) in its own folder; returns the run folder.
fn demo(name: &str) -> PathBuf {
    let out = tmp(name);
    let o = Command::new(BIN)
        .args([
            "demo",
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "200",
            "--chains",
            "2",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("run")
}

/// One demo run folder shared by the read-only tests.
fn shared_demo() -> &'static Path {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| demo("shared"))
}

/// A running `pairlift view`, killed when dropped.
struct Viewer {
    child: Child,
    port: u16,
}

impl Viewer {
    fn start(dir: &Path) -> Viewer {
        let mut child = Command::new(BIN)
            .args(["view", dir.to_str().unwrap(), "--port", "0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no URL in {line:?}"));
        assert!(url.starts_with("http://127.0.0.1:"), "{url}");
        let port = url["http://127.0.0.1:".len()..]
            .trim_end_matches('/')
            .parse()
            .unwrap();
        Viewer { child, port }
    }

    /// Sends one request as written; returns (status, headers, body).
    fn raw(&self, method: &str, target: &str, extra: &str) -> (u16, String, Vec<u8>) {
        let mut s = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        write!(
            s,
            "{method} {target} HTTP/1.0\r\nHost: 127.0.0.1:{}\r\n{extra}\r\n",
            self.port
        )
        .unwrap();
        let mut buf = Vec::new();
        s.read_to_end(&mut buf).unwrap();
        let split = buf
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("a complete response");
        let head = String::from_utf8_lossy(&buf[..split]).to_string();
        let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
        (status, head, buf[split + 4..].to_vec())
    }

    fn get(&self, target: &str) -> (u16, String) {
        let (s, _, b) = self.raw("GET", target, "");
        (s, String::from_utf8_lossy(&b).to_string())
    }

    fn json(&self, method: &str, target: &str) -> (u16, Value) {
        let (s, _, b) = self.raw(method, target, "");
        let v = serde_json::from_slice(&b)
            .unwrap_or_else(|e| panic!("{target}: {e}: {}", String::from_utf8_lossy(&b)));
        (s, v)
    }

    fn alive(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// (threads, resident kB) of the server process.
    fn threads_and_rss(&self) -> (u64, u64) {
        let s = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        let field = |name: &str| -> u64 {
            s.lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_whitespace().nth(1))
                .unwrap()
                .parse()
                .unwrap()
        };
        (field("Threads:"), field("VmRSS:"))
    }

    /// Waits for restart `id` to leave "running"; returns its final state.
    fn wait_restart(&self, id: u64) -> Value {
        let t0 = Instant::now();
        loop {
            let (code, v) = self.json("GET", &format!("/api/restart/{id}"));
            assert_eq!(code, 200, "{v}");
            if v["status"] != "running" {
                return v;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "restart {id} hangs"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn serves_the_page_and_the_runs_samples_on_loopback_only() {
    let dir = shared_demo();
    let v = Viewer::start(dir);
    let (code, head, body) = v.raw("GET", "/", "");
    assert_eq!(code, 200);
    assert!(head.contains("text/html") && head.contains("Content-Security-Policy"));
    assert!(String::from_utf8_lossy(&body).contains("/viewer.js"));
    for asset in ["/viewer.js", "/viewer.css"] {
        assert_eq!(v.get(asset).0, 200, "{asset}");
    }

    let (code, run) = v.json("GET", "/api/run");
    assert_eq!(code, 200, "{run}");
    let src = &run["sources"][0];
    assert_eq!(src["samples"], 400);
    assert_eq!(src["chains"].as_array().unwrap().len(), 2);
    assert_eq!(run["bones"].as_array().unwrap().len(), 16);
    assert_eq!(run["annotations_count"], 300);

    let (code, page) = v.json("GET", "/api/samples?src=0&chain=1&from=3&to=5");
    assert_eq!(code, 200, "{page}");
    assert_eq!(page["total"], 200);
    let samples = page["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 2);
    assert_eq!(samples[0]["i"], 3);
    assert_eq!(
        samples[0]["step"], 4,
        "chain 1's fourth sample is its step 4"
    );
    let joints = samples[0]["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 34);
    assert!(
        joints
            .iter()
            .all(|j| j.as_array().unwrap().len() == 3 && j[1].as_f64().unwrap().is_finite())
    );

    let row = samples[0]["row"].as_u64().unwrap();
    let (code, near) = v.json("GET", &format!("/api/nearest?src=0&row={row}"));
    assert_eq!(code, 200, "{near}");
    assert_eq!(near["chain"], 1);
    let list = near["annotations"].as_array().unwrap();
    assert_eq!(list.len(), 3);
    let d: Vec<f64> = list.iter().map(|a| a["d_i"].as_f64().unwrap()).collect();
    assert!(d[0] <= d[1] && d[1] <= d[2] && d[0] >= 0.0, "{d:?}");
    assert_eq!(list[0]["points"].as_array().unwrap().len(), 34);
    assert!(
        list[0]["sequence"]
            .as_str()
            .unwrap()
            .starts_with("demo-clip-")
    );

    let (code, text) = v.get("/files/run.json");
    assert_eq!(code, 200);
    assert_eq!(text, std::fs::read_to_string(dir.join("run.json")).unwrap());

    // Bad parameters are answered, not crashed on.
    for t in [
        "/api/samples?chain=9",
        "/api/samples?from=x",
        "/api/nearest",
        "/api/nearest?row=99999",
        "/api/samples?src=77",
        "/api/restart/0",
        "/api/restart/12345/samples",
        "/api/nope",
    ] {
        let (code, v) = v.json("GET", t);
        assert!((400..500).contains(&code), "{t}: {code}");
        assert!(v["error"].is_string(), "{t}: {v}");
    }
    let (code, _) = v.json("POST", "/api/restart?row=999999");
    assert_eq!(code, 422);
    let (code, _) = v.json("POST", "/api/restart?row=3&steps=0");
    assert_eq!(code, 422);

    // Requests naming another host (DNS rebinding) or posted from another site are refused.
    let mut s = TcpStream::connect(("127.0.0.1", v.port)).unwrap();
    write!(
        s,
        "GET /api/run HTTP/1.0\r\nHost: attacker.example:{}\r\n\r\n",
        v.port
    )
    .unwrap();
    let mut r = String::new();
    s.read_to_string(&mut r).unwrap();
    assert!(
        r.starts_with("HTTP/1.0 403") || r.starts_with("HTTP/1.1 403"),
        "{r}"
    );
    let (code, _, _) = v.raw(
        "POST",
        "/api/restart?row=3",
        "Origin: http://attacker.example\r\n",
    );
    assert_eq!(code, 403);

    // The socket listens on 127.0.0.1 only (/proc/net/tcp: local address 0100007F:PORT, LISTEN).
    let tcp = std::fs::read_to_string("/proc/net/tcp").unwrap();
    let ours: Vec<&str> = tcp
        .lines()
        .filter(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.len() > 3 && f[1].ends_with(&format!(":{:04X}", v.port)) && f[3] == "0A"
        })
        .collect();
    assert_eq!(ours.len(), 1, "{ours:?}");
    assert!(
        ours[0]
            .split_whitespace()
            .nth(1)
            .unwrap()
            .starts_with("0100007F:")
    );
    let tcp6 = std::fs::read_to_string("/proc/net/tcp6").unwrap_or_default();
    assert!(
        !tcp6.lines().any(|l| l
            .split_whitespace()
            .nth(1)
            .is_some_and(|a| a.ends_with(&format!(":{:04X}", v.port)))),
        "no IPv6 listener"
    );
}

#[test]
fn path_traversal_is_refused() {
    let dir = shared_demo();
    let v = Viewer::start(dir);
    let run_json = std::fs::read_to_string(dir.join("run.json")).unwrap();
    for t in [
        "/../etc/passwd",
        "/../../../../../../etc/passwd",
        "/files/../run.json",
        "/files/../../annotations.json",
        "/files/../../../../../../etc/passwd",
        "/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
        "/files/%2e%2e/%2e%2e/annotations.json",
        "/files/..%2f..%2fannotations.json",
        "/files/%252e%252e/run.json",
        "/files/.%2e/run.json",
        "/files/%c0%ae%c0%ae/run.json",
        "/files/..%5c..%5crun.json",
        "/files/..\\..\\run.json",
        "/files/%00run.json",
        "/files/run.json%00",
        "/files/samples.npy/../../annotations.json",
        "/viewer.js/../../../Cargo.toml",
        "/api/samples/../../etc/passwd",
        "/etc/passwd",
        "//etc/passwd",
        "/files//etc/passwd",
        "/files/%2Fetc%2Fpasswd",
        "/files/checkpoint/commit.json",
        "/files/annotations.json",
        "/files/./run.json",
        "http://127.0.0.1/../etc/passwd",
        "/files/%zz",
    ] {
        let (code, _, body) = v.raw("GET", t, "");
        let body = String::from_utf8_lossy(&body);
        assert!(code == 400 || code == 404, "{t}: {code}");
        assert!(
            !body.contains("root:")
                && !body.contains("\"pairlift.run\"")
                && !body.contains("[workspace]"),
            "{t} leaked a file: {body}"
        );
        assert_ne!(body, run_json, "{t} served run.json");
    }
    // The same, posted.
    let (code, _, _) = v.raw("POST", "/api/restart/../../etc/passwd", "");
    assert!(code == 400 || code == 404);
    assert_eq!(v.get("/files/run.json").0, 200, "the server still answers");
}

/// The page and the API for a broken run folder: (page status, page, API status, API error).
fn broken(dir: &Path) -> (u16, String, u16, String) {
    let mut v = Viewer::start(dir);
    let (code, page) = v.get("/");
    let (api, run) = v.json("GET", "/api/run");
    assert!(v.alive(), "the server outlives a broken run folder");
    (
        code,
        page,
        api,
        run["error"].as_str().unwrap_or("").to_string(),
    )
}

#[test]
fn a_missing_or_malformed_run_folder_gives_a_clear_page() {
    // No run folder at all (missing, a demo folder, an empty folder): refused at once, no server.
    let refused = |dir: &Path| -> String {
        let o = Command::new(BIN)
            .args(["view", dir.to_str().unwrap(), "--port", "0"])
            .output()
            .unwrap();
        assert!(!o.status.success() && o.stdout.is_empty(), "{o:?}");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let missing = tmp("missing");
    let err = refused(&missing);
    assert!(
        err.contains("no such folder") && err.contains(missing.to_str().unwrap()),
        "{err}"
    );
    let good = demo("broken");
    let err = refused(good.parent().unwrap());
    assert!(err.contains("this is a demo folder"), "{err}");
    let empty = tmp("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = refused(&empty);
    assert!(err.contains("run.json"), "{err}");

    // A run folder with damaged files: served, the error on the page.

    let copy = |name: &str| -> PathBuf {
        let d = tmp(name);
        std::fs::create_dir_all(&d).unwrap();
        for f in ["run.json", "samples.npy", "samples.csv"] {
            std::fs::copy(good.join(f), d.join(f)).unwrap();
        }
        d
    };
    let d = copy("garbage-json");
    std::fs::write(d.join("run.json"), "{not json").unwrap();
    let (code, page, _, err) = broken(&d);
    assert_eq!(code, 500);
    assert!(
        page.contains("run.json") && err.contains("run.json"),
        "{err}"
    );

    let d = copy("short-npy");
    let npy = std::fs::read(d.join("samples.npy")).unwrap();
    std::fs::write(d.join("samples.npy"), &npy[..npy.len() - 1000]).unwrap();
    let (_, page, _, err) = broken(&d);
    assert!(
        err.contains("samples.npy") && err.contains("header counts 400"),
        "{err}"
    );
    assert!(page.contains("header counts 400"));

    let d = copy("not-npy");
    std::fs::write(d.join("samples.npy"), b"hello").unwrap();
    let (_, _, _, err) = broken(&d);
    assert!(err.contains("samples.npy"), "{err}");

    let d = copy("short-csv");
    let csv = std::fs::read_to_string(d.join("samples.csv")).unwrap();
    let half: String = csv.lines().take(100).map(|l| format!("{l}\n")).collect();
    std::fs::write(d.join("samples.csv"), half).unwrap();
    let (_, _, _, err) = broken(&d);
    assert!(
        err.contains("samples.csv") && err.contains("99 rows"),
        "{err}"
    );

    let d = copy("bad-csv");
    std::fs::write(d.join("samples.csv"), csv.replacen("\n0,1,", "\n0,one,", 1)).unwrap();
    let (_, _, _, err) = broken(&d);
    assert!(
        err.contains("samples.csv") && err.contains("row 1 is malformed"),
        "{err}"
    );

    // The error page quotes file names and messages safely.
    let d = copy("<script>");
    std::fs::write(d.join("run.json"), "{not json").unwrap();
    let (_, page, _, _) = broken(&d);
    assert!(!page.contains("<script>") && page.contains("&lt;script&gt;"));
    for name in [
        "broken",
        "empty",
        "garbage-json",
        "short-npy",
        "not-npy",
        "short-csv",
        "bad-csv",
        "<script>",
    ] {
        let _ = std::fs::remove_dir_all(tmp(name));
    }
}

#[test]
fn many_restarts_keep_threads_and_memory_bounded() {
    let dir = demo("restarts");
    let mut v = Viewer::start(&dir);
    let (_, run) = v.json("GET", "/api/samples?chain=1&from=50&to=51");
    let (row, step) = (
        run["samples"][0]["row"].as_u64().unwrap(),
        run["samples"][0]["step"].as_u64().unwrap(),
    );
    const N: u64 = 40;
    const STEPS: u64 = 60;
    let mut seen = Vec::new();
    for k in 1..=N {
        let (code, r) = v.json(
            "POST",
            &format!("/api/restart?src=0&row={row}&steps={STEPS}"),
        );
        assert_eq!(code, 200, "{r}");
        assert_eq!(r["id"], k);
        let fin = v.wait_restart(k);
        assert_eq!(fin["status"], "complete", "{fin}");
        seen.push(v.threads_and_rss());
    }
    // Restarts posted faster than they run: each stops the one before.
    for k in N + 1..=N + 5 {
        let (code, r) = v.json(
            "POST",
            &format!("/api/restart?src=0&row={row}&steps=100000"),
        );
        assert_eq!((code, r["id"].as_u64()), (200, Some(k)), "{r}");
        seen.push(v.threads_and_rss());
    }
    let (code, r) = v.json("POST", &format!("/api/restart/{}/stop", N + 5));
    assert_eq!((code, r["stopped"].as_bool()), (200, Some(true)), "{r}");
    for k in N + 1..=N + 5 {
        assert_eq!(v.wait_restart(k)["status"], "stopped");
    }
    seen.push(v.threads_and_rss());
    assert!(v.alive());
    eprintln!("threads and resident kB after each restart: {seen:?}");
    let threads_base = seen[0].0;
    let threads_max = seen.iter().map(|s| s.0).max().unwrap();
    assert!(
        threads_max <= threads_base + 2,
        "threads grow with restarts: {seen:?}"
    );
    // Memory settles once the viewer's cache of read restarts is full (8). Over the last 30
    // restarts it may grow by allocator noise (measured: about 5 kB a restart on average, with
    // one-off jumps of up to 250 kB as the heap extends), not by a restart's worth (about 35 kB,
    // 1 MB over 30) each. Over 10 restarts with a 256 kB bound a single jump failed it in CI.
    // The heap also shrinks now and then (a dip of 900 kB at restart 10 once failed it, with
    // no growth after): so the base is the peak of the first 10.
    let rss10 = seen[..10].iter().map(|s| s.1).max().unwrap();
    let rss_end = seen[N as usize - 1].1;
    assert!(
        rss_end < rss10 + 600,
        "resident memory grows with restarts: {rss10} kB after 10, {rss_end} kB after {N}"
    );

    // Each restart is a run folder whose run.json names its parent.
    for k in [1, N] {
        let d = dir.join(format!("restarts/{k:03}"));
        let m: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("run.json")).unwrap()).unwrap();
        assert_eq!(m["status"], "complete");
        assert_eq!(m["samples"], STEPS);
        assert_eq!(m["settings"]["chains"], 1);
        let p = &m["parent"];
        assert_eq!(
            p["run"],
            Value::from(std::fs::canonicalize(&dir).unwrap().to_str().unwrap())
        );
        assert_eq!(
            (p["row"].as_u64(), p["chain"].as_u64(), p["step"].as_u64()),
            (Some(row), Some(1), Some(step))
        );
        let seed0 = &m["seed_pairs"][0][0];
        let (_, s) = v.json("GET", "/api/samples?chain=1&from=50&to=51");
        let j0 = &s["samples"][0]["joints"][0];
        assert!((seed0[0].as_f64().unwrap() - j0[0].as_f64().unwrap()).abs() < 1e-3);
    }
    let (_, page) = v.json(
        "GET",
        &format!("/api/restart/{N}/samples?from={}", STEPS - 10),
    );
    assert_eq!(page["samples"].as_array().unwrap().len(), 10);
    assert_eq!(page["total"], STEPS);
    // A restart of a restart names the restart as its parent.
    let (code, r) = v.json("POST", "/api/restart?src=3&row=5&steps=20");
    assert_eq!(code, 200, "{r}");
    let id = r["id"].as_u64().unwrap();
    assert_eq!(v.wait_restart(id)["status"], "complete");
    let (_, info) = v.json("GET", &format!("/api/restart/{id}"));
    assert_eq!(info["source"]["parent"]["source"], 3);
    assert!(
        info["source"]["parent"]["run"]
            .as_str()
            .unwrap()
            .ends_with("restarts/003")
    );
    let (_, run) = v.json("GET", "/api/run");
    assert_eq!(run["sources"].as_array().unwrap().len() as u64, 1 + id);
    drop(v);
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn sigterm_stops_a_running_restart_so_sample_can_resume_it() {
    let dir = demo("sigterm");
    let mut v = Viewer::start(&dir);
    let (code, r) = v.json("POST", "/api/restart?row=10&steps=1000");
    assert_eq!(code, 200, "{r}");
    let t0 = Instant::now();
    loop {
        let (_, p) = v.json("GET", "/api/restart/1/samples?from=0");
        if p["total"].as_u64().unwrap() > 0 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no samples: {p}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill")
        .args(["-TERM", &v.child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let st = v.child.wait().unwrap();
    assert!(st.success(), "the viewer stops cleanly on SIGTERM: {st:?}");
    let d = dir.join("restarts/001");
    let read = || -> Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("run.json")).unwrap()).unwrap()
    };
    let m = read();
    assert_eq!(m["status"], "interrupted", "{m}");
    assert!(m["samples"].as_u64().unwrap() < 1000);
    let o = Command::new(BIN)
        .args(["sample", "--resume", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = read();
    assert_eq!(
        (m["status"].as_str(), m["samples"].as_u64()),
        (Some("complete"), Some(1000))
    );
    assert_eq!(m["parent"]["row"], 10, "resuming keeps the parent link");
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}
