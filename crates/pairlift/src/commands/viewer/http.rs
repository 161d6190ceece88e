//! The viewer's routes: its own assets, a JSON API over the run folders, and nothing else. No
//! route maps a request path to a file; paths with `..`, backslashes or bad escapes are refused.

use super::data::{Sources, sample_json};
use super::restart::{From, Restarts, State, state_json};
use pairlift_core::skeleton::bones;
use serde_json::{Value, json};
use std::collections::HashMap;

const INDEX_HTML: &str = include_str!("../../../assets/index.html");
const VIEWER_JS: &str = include_str!("../../../assets/viewer.js");
const VIEWER_CSS: &str = include_str!("../../../assets/viewer.css");

/// Most samples one /api/samples answer holds.
pub const MAX_PAGE: usize = 2000;

/// A response before it is sent.
pub struct Reply {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
    /// A download name for run-folder files.
    pub attachment: Option<String>,
}

impl Reply {
    fn json(status: u16, v: &Value) -> Reply {
        Reply {
            status,
            content_type: "application/json; charset=utf-8",
            body: v.to_string().into_bytes(),
            attachment: None,
        }
    }
    fn error(status: u16, msg: impl std::fmt::Display) -> Reply {
        Reply::json(status, &json!({"error": msg.to_string()}))
    }
    fn text(status: u16, content_type: &'static str, body: &str) -> Reply {
        Reply {
            status,
            content_type,
            body: body.as_bytes().to_vec(),
            attachment: None,
        }
    }
}

/// Decodes `%XX` escapes; `None` for a bad escape or a result that is not UTF-8.
pub fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let hex = b.get(i + 1..i + 3)?;
                let h = std::str::from_utf8(hex).ok()?;
                out.push(u8::from_str_radix(h, 16).ok()?);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// Splits a request target into a checked, decoded path and its query parameters; `Err` holds
/// why the target is refused (answered 400).
pub fn parse_target(target: &str) -> Result<(String, HashMap<String, String>), &'static str> {
    if !target.starts_with('/') || target.starts_with("//") {
        return Err("the request target must be a path on this server");
    }
    let (raw_path, raw_query) = target.split_once('?').unwrap_or((target, ""));
    let path = percent_decode(raw_path).ok_or("bad escape in the path")?;
    if path.split('/').any(|seg| seg == ".." || seg == ".")
        || path.contains('\\')
        || path.contains('\0')
        || path.contains("//")
    {
        return Err("path refused");
    }
    let mut query = HashMap::new();
    for kv in raw_query.split('&').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
        let k = percent_decode(k).ok_or("bad escape in the query")?;
        let v = percent_decode(v).ok_or("bad escape in the query")?;
        query.insert(k, v);
    }
    Ok((path, query))
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page shown instead of the viewer when the run folder cannot be read.
pub fn error_page(dir: &std::path::Path, err: &str) -> String {
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>pairlift view: error</title>\
         <link rel=\"stylesheet\" href=\"/viewer.css\"></head>\n<body class=\"error-page\"><main>\
         <h1>pairlift view cannot show this run folder</h1>\n<p class=\"path\">{}</p>\n\
         <pre id=\"error\">{}</pre>\n<p>A run folder holds <code>run.json</code>, <code>samples.npy</code> and \
         <code>samples.csv</code>, as <code>pairlift sample --out DIR</code> writes them; \
         <code>pairlift demo --out DIR</code> makes one at <code>DIR/run</code>. Fix the folder and reload this page.</p>\
         </main></body></html>\n",
        escape_html(&dir.display().to_string()),
        escape_html(err)
    )
}

fn param<T: std::str::FromStr>(
    q: &HashMap<String, String>,
    name: &str,
    default: Option<T>,
) -> Result<T, Reply> {
    match q.get(name) {
        Some(v) => v
            .parse()
            .map_err(|_| Reply::error(400, format!("parameter {name}={v:?} is not valid"))),
        None => default.ok_or_else(|| Reply::error(400, format!("parameter {name} is missing"))),
    }
}

/// Everything a request may touch.
pub struct App {
    pub sources: Sources,
    pub restarts: Restarts,
}

impl App {
    /// Answers one request (method, request target).
    pub fn handle(&self, method: &str, target: &str) -> Reply {
        let (path, q) = match parse_target(target) {
            Ok(p) => p,
            Err(why) => return Reply::error(400, why),
        };
        let r = match (method, path.as_str()) {
            ("GET" | "HEAD", "/" | "/index.html") => Ok(self.index()),
            ("GET" | "HEAD", "/viewer.js") => Ok(Reply::text(
                200,
                "text/javascript; charset=utf-8",
                VIEWER_JS,
            )),
            ("GET" | "HEAD", "/viewer.css") => {
                Ok(Reply::text(200, "text/css; charset=utf-8", VIEWER_CSS))
            }
            ("GET" | "HEAD", "/favicon.ico") => Ok(Reply::text(204, "text/plain", "")),
            ("GET", "/api/run") => self.api_run(),
            ("GET", "/api/samples") => self.api_samples(&q),
            ("GET", "/api/nearest") => self.api_nearest(&q),
            ("POST", "/api/restart") => self.api_restart(&q),
            ("GET", p) if p.starts_with("/files/") => self.file(&p[7..], &q),
            ("GET", p) if p.starts_with("/api/restart/") => {
                self.api_restart_get(&p["/api/restart/".len()..], &q)
            }
            ("POST", p) if p.starts_with("/api/restart/") && p.ends_with("/stop") => {
                let id = &p["/api/restart/".len()..p.len() - "/stop".len()];
                self.api_restart_stop(id)
            }
            (_, p) if p.starts_with("/api/") => Err(Reply::error(404, "no such API route")),
            _ => Err(Reply::text(404, "text/plain; charset=utf-8", "not found\n")),
        };
        r.unwrap_or_else(|e| e)
    }

    fn index(&self) -> Reply {
        match self.sources.get(0) {
            Ok(_) => Reply::text(200, "text/html; charset=utf-8", INDEX_HTML),
            Err(e) => Reply::text(
                500,
                "text/html; charset=utf-8",
                &error_page(self.sources.root(), &format!("{e:#}")),
            ),
        }
    }

    fn api_run(&self) -> Result<Reply, Reply> {
        let run = self
            .sources
            .get(0)
            .map_err(|e| Reply::error(500, format!("{e:#}")))?;
        let mut sources = vec![run.summary()];
        for id in self.sources.restart_ids() {
            match self.sources.get(id) {
                Ok(s) => {
                    let mut v = s.summary();
                    v["state"] = state_json(self.restarts.state(id).as_ref(), Some(&s));
                    sources.push(v);
                }
                // A restart that has not written its first block yet: its run.json only.
                Err(_) if self.restarts.state(id) == Some(State::Running) => {
                    let m = pairlift_io::run::read_meta(&self.sources.dir(id)).ok();
                    let m = m.as_ref();
                    sources.push(json!({"id": id, "label": format!("restart {id:03}"),
                        "dir": self.sources.dir(id), "status": "running", "samples": 0,
                        "steps": m.map(|m| m.settings.steps), "thin": m.map(|m| m.settings.thin),
                        "parent": m.and_then(|m| m.parent.clone()),
                        "chains": [{"chain": 0, "samples": 0, "acceptance": 0.0}],
                        "state": {"status": "running"}}));
                }
                Err(e) => sources.push(json!({"id": id, "label": format!("restart {id:03}"),
                    "error": format!("{e:#}"), "chains": [],
                    "state": state_json(self.restarts.state(id).as_ref(), None)})),
            }
        }
        let kb = self.sources.knowledge();
        Ok(Reply::json(
            200,
            &json!({
                "dir": self.sources.root(),
                "name": self.sources.root().file_name().map(|n| n.to_string_lossy().to_string()),
                "settings": run.meta.settings,
                "annotations": run.meta.inputs.annotations,
                "annotations_count": kb.as_ref().map(|k| k.len()).ok(),
                "annotations_error": kb.as_ref().err().map(|e| format!("{e:#}")),
                "bones": bones().map(|(p, c)| [p, c]).collect::<Vec<_>>(),
                "sources": sources,
                "running": self.restarts.running(),
                "restarts_started": self.restarts.started(),
            }),
        ))
    }

    fn samples(&self, src: usize, chain: usize, from: usize, to: usize) -> Result<Value, Reply> {
        let s = self
            .sources
            .get(src)
            .map_err(|e| Reply::error(404, format!("source {src}: {e:#}")))?;
        let rows = s
            .chains
            .get(chain)
            .ok_or_else(|| Reply::error(404, format!("source {src} has no chain {chain}")))?;
        let to = to.min(rows.len()).min(from.saturating_add(MAX_PAGE));
        let from = from.min(to);
        let picked = &rows[from..to];
        let joints = s
            .joints(picked)
            .map_err(|e| Reply::error(500, format!("{e:#}")))?;
        let samples: Vec<Value> = picked
            .iter()
            .zip(&joints)
            .enumerate()
            .map(|(k, (&row, j))| sample_json(from + k, row, &s.rows[row], j))
            .collect();
        Ok(
            json!({"src": src, "chain": chain, "from": from, "total": rows.len(),
                  "status": s.status(), "samples": samples}),
        )
    }

    fn api_samples(&self, q: &HashMap<String, String>) -> Result<Reply, Reply> {
        let v = self.samples(
            param(q, "src", Some(0))?,
            param(q, "chain", Some(0))?,
            param(q, "from", Some(0))?,
            param(q, "to", Some(usize::MAX))?,
        )?;
        Ok(Reply::json(200, &v))
    }

    fn api_nearest(&self, q: &HashMap<String, String>) -> Result<Reply, Reply> {
        let src: usize = param(q, "src", Some(0))?;
        let row: usize = param(q, "row", None)?;
        let s = self
            .sources
            .get(src)
            .map_err(|e| Reply::error(404, format!("source {src}: {e:#}")))?;
        let m = *s
            .rows
            .get(row)
            .ok_or_else(|| Reply::error(404, format!("source {src} has no row {row}")))?;
        let kb = self
            .sources
            .knowledge()
            .map_err(|e| Reply::error(500, format!("annotations: {e:#}")))?;
        let j = s
            .joints(&[row])
            .map_err(|e| Reply::error(500, format!("{e:#}")))?;
        let mut v = super::data::nearest(
            &kb,
            &pairlift_core::PosePair::from_stored(&j[0]),
            &s.views[m.chain],
        )
        .map_err(|e| Reply::error(422, format!("{e:#}")))?;
        v["src"] = json!(src);
        v["row"] = json!(row);
        v["chain"] = json!(m.chain);
        v["step"] = json!(m.step);
        Ok(Reply::json(200, &v))
    }

    fn api_restart(&self, q: &HashMap<String, String>) -> Result<Reply, Reply> {
        let src: usize = param(q, "src", Some(0))?;
        let row: usize = param(q, "row", None)?;
        let steps: Option<u64> = match q.get("steps") {
            Some(_) => Some(param(q, "steps", None)?),
            None => None,
        };
        let s = self
            .sources
            .get(src)
            .map_err(|e| Reply::error(404, format!("source {src}: {e:#}")))?;
        let id = self
            .restarts
            .start(
                self.sources.root(),
                From {
                    source: &s,
                    row,
                    steps,
                },
            )
            .map_err(|e| Reply::error(422, format!("restart: {e:#}")))?;
        eprintln!(
            "pairlift view: restart {id:03} from source {src}, row {row}: {}",
            self.sources.dir(id).display()
        );
        Ok(Reply::json(
            200,
            &json!({"id": id, "dir": self.sources.dir(id), "status": "running"}),
        ))
    }

    fn restart_id(&self, s: &str) -> Result<usize, Reply> {
        match s.parse::<usize>() {
            Ok(id) if id > 0 => Ok(id),
            _ => Err(Reply::error(404, "no such restart")),
        }
    }

    fn api_restart_get(&self, rest: &str, q: &HashMap<String, String>) -> Result<Reply, Reply> {
        let (id, tail) = rest.split_once('/').unwrap_or((rest, ""));
        let id = self.restart_id(id)?;
        let state = self.restarts.state(id);
        let loaded = self.sources.get(id);
        if state.is_none() && loaded.is_err() {
            return Err(Reply::error(404, format!("no restart {id}")));
        }
        let mut v = state_json(state.as_ref(), loaded.as_ref().ok().map(|s| &**s));
        v["id"] = json!(id);
        v["dir"] = json!(self.sources.dir(id));
        match tail {
            "" => {
                if let Ok(s) = &loaded {
                    v["source"] = s.summary();
                }
            }
            "samples" => {
                let from: usize = param(q, "from", Some(0))?;
                // A restart that has not written its first block yet has no samples.
                let page = match &loaded {
                    Ok(_) => self.samples(id, 0, from, usize::MAX)?,
                    Err(_) => {
                        json!({"src": id, "chain": 0, "from": from, "total": 0, "samples": []})
                    }
                };
                v["from"] = page["from"].clone();
                v["total"] = page["total"].clone();
                v["samples"] = page["samples"].clone();
            }
            _ => return Err(Reply::error(404, "no such API route")),
        }
        Ok(Reply::json(200, &v))
    }

    fn api_restart_stop(&self, id: &str) -> Result<Reply, Reply> {
        let id = self.restart_id(id)?;
        let stopped = self.restarts.stop(id);
        Ok(Reply::json(
            200,
            &json!({"id": id, "stopped": stopped,
                    "status": self.restarts.state(id).map(|s| s.name()).unwrap_or("unknown")}),
        ))
    }

    /// The run folder's own files, by fixed name only.
    fn file(&self, name: &str, q: &HashMap<String, String>) -> Result<Reply, Reply> {
        let content_type = match name {
            "run.json" => "application/json; charset=utf-8",
            "samples.csv" => "text/csv; charset=utf-8",
            "samples.npy" => "application/octet-stream",
            _ => return Err(Reply::text(404, "text/plain; charset=utf-8", "not found\n")),
        };
        let src: usize = param(q, "src", Some(0))?;
        if src > 0 && !self.sources.restart_ids().contains(&src) {
            return Err(Reply::error(404, format!("no restart {src}")));
        }
        let p = self.sources.dir(src).join(name);
        let body =
            std::fs::read(&p).map_err(|e| Reply::error(404, format!("{}: {e}", p.display())))?;
        Ok(Reply {
            status: 200,
            content_type,
            body,
            attachment: Some(if src == 0 {
                name.to_string()
            } else {
                format!("restart-{src:03}-{name}")
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_with_dot_segments_or_bad_escapes_are_refused() {
        for t in [
            "/../etc/passwd",
            "/files/../run.json",
            "/%2e%2e/%2e%2e/etc/passwd",
            "/files/%2E%2E%2Fsamples.npy",
            "/files/..%2f..%2fetc%2fpasswd",
            "//etc/passwd",
            "/files//etc/passwd",
            "/files/%2Fetc%2Fpasswd",
            "/files/..\\run.json",
            "/files/%5c..%5crun.json",
            "/a%00b",
            "/%zz",
            "/%c0%ae%c0%ae/etc/passwd",
            "http://example.invalid/etc/passwd",
            "etc/passwd",
            "*",
        ] {
            assert!(parse_target(t).is_err(), "{t} accepted");
        }
        let (p, q) = parse_target("/api/samples?src=1&chain=0&from=10").unwrap();
        assert_eq!(p, "/api/samples");
        assert_eq!(q["src"], "1");
        assert_eq!(q["from"], "10");
        assert_eq!(parse_target("/viewer.js").unwrap().0, "/viewer.js");
    }

    #[test]
    fn the_error_page_escapes_what_it_quotes() {
        let p = error_page(std::path::Path::new("/tmp/<x>"), "bad \"json\" & <b>");
        assert!(p.contains("/tmp/&lt;x&gt;") && p.contains("bad &quot;json&quot; &amp; &lt;b&gt;"));
    }
}
