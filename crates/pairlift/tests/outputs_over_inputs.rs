//! No output over an input, by any path (issue 30): every command that writes a file, each of
//! its file outputs pointed at its input by every kind of alias (the same path, another
//! spelling of it, a symbolic link, a hard link, a path through a linked folder), with and
//! without --force, is refused before any work, and the input keeps its bytes.
#![cfg(unix)]

use std::path::Path;

mod common;

fn pairlift(dir: &Path, args: &[String]) -> (i32, String) {
    let (rc, _, err) = common::pairlift_in(dir, args);
    (rc, err)
}

#[test]
fn no_output_lands_on_an_input_by_any_name() {
    let d = common::fresh_dir("alias", "all");
    let seqs = pairlift::demo_annotations(1);
    let n: usize = seqs.iter().map(|s| s.frames.len()).sum();
    let couple = pairlift_core::demo::couple(4.0);
    let truth = pairlift_core::demo::animation(1.0);
    let inputs = [
        ("ann.json", pairlift_io::json::annotations_json(&seqs)),
        ("seed.json", pairlift_io::json::posepairs_json(&[couple])),
        ("truth.json", pairlift_io::json::posepairs_json(&truth[..3])),
        (
            "oracle.json",
            pairlift_io::json::posepairs_json(&vec![couple; n]),
        ),
    ];
    for (f, text) in &inputs {
        std::fs::write(d.join(f), text).unwrap();
    }
    let (rc, err) = pairlift(
        &d,
        &[
            "sample",
            "--annotations",
            "ann.json",
            "--seeds",
            "seed.json",
            "--out",
            "run",
            "--chains",
            "1",
            "--steps",
            "20",
            "--warmup",
            "0",
        ]
        .map(String::from),
    );
    assert_eq!(rc, 0, "{err}");
    std::fs::create_dir_all(d.join("sub")).unwrap();
    std::os::unix::fs::symlink(&d, d.join("sub/up")).unwrap();
    // (command with OUT where the output goes, its input there)
    let commands: [(&[&str], &str); 8] = [
        (
            &[
                "seed",
                "--annotations",
                "ann.json",
                "--best",
                "2",
                "--out",
                "OUT",
            ],
            "ann.json",
        ),
        (
            &["convert", "seed.json", "-o", "OUT", "--to", "json"],
            "seed.json",
        ),
        (
            &[
                "complete",
                "--run",
                "run",
                "--annotations",
                "ann.json",
                "--nearest",
                "3",
                "--out",
                "OUT",
            ],
            "ann.json",
        ),
        (
            &[
                "complete",
                "--run",
                "run",
                "--annotations",
                "ann.json",
                "--nearest",
                "3",
                "--out",
                "c.json",
                "--points-out",
                "OUT",
            ],
            "ann.json",
        ),
        (
            &[
                "lift",
                "--run",
                "run",
                "--annotations",
                "ann.json",
                "--out",
                "OUT",
            ],
            "ann.json",
        ),
        (
            &[
                "eval",
                "gap",
                "--run",
                "run",
                "--ground-truth",
                "truth.json",
                "--oracle",
                "oracle.json",
                "--json",
                "OUT",
            ],
            "truth.json",
        ),
        (
            &[
                "eval",
                "coverage",
                "--run",
                "run",
                "--ground-truth",
                "truth.json",
                "--json",
                "OUT",
            ],
            "truth.json",
        ),
        (
            &[
                "complete",
                "eval",
                "--run",
                "run",
                "--truth",
                "truth.json",
                "--frames",
                "3",
                "--nearest",
                "3",
                "--json",
                "OUT",
            ],
            "truth.json",
        ),
    ];
    let mut failed = Vec::new();
    let mut cases = 0;
    for (args, input) in commands {
        // The aliases of `input`: made afresh for each command.
        let sym = format!("sym-{input}");
        let hard = format!("hard-{input}");
        let _ = std::fs::remove_file(d.join(&sym));
        let _ = std::fs::remove_file(d.join(&hard));
        std::os::unix::fs::symlink(d.join(input), d.join(&sym)).unwrap();
        std::fs::hard_link(d.join(input), d.join(&hard)).unwrap();
        let aliases = [
            input.to_string(),
            format!("./{input}"),
            format!("sub/../{input}"),
            d.join(input).display().to_string(),
            sym,
            hard,
            format!("sub/up/{input}"),
        ];
        for alias in &aliases {
            for force in [false, true] {
                cases += 1;
                let mut a: Vec<String> = args
                    .iter()
                    .map(|x| {
                        if *x == "OUT" {
                            alias.clone()
                        } else {
                            x.to_string()
                        }
                    })
                    .collect();
                if force {
                    a.push("--force".into());
                }
                let (rc, err) = pairlift(&d, &a);
                let kept = inputs
                    .iter()
                    .all(|(f, text)| std::fs::read_to_string(d.join(f)).unwrap() == *text);
                let words = err.contains("the command's input")
                    || (!force && err.contains("exists already"));
                if rc != 2 || !kept || !words || err.contains("panicked") {
                    failed.push(format!(
                        "`pairlift {}`: exit {rc}, input kept {kept}: {err}",
                        a.join(" ")
                    ));
                }
            }
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {cases} cases wrote over an input or said it unclearly:\n{}",
        failed.len(),
        failed.join("\n")
    );
    let _ = std::fs::remove_dir_all(&d);
}
