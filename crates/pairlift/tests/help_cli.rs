//! Every command's `--help` ends with examples a newcomer can copy.

use std::process::Command;

#[test]
fn every_command_has_examples_in_its_help() {
    let commands: [&[&str]; 16] = [
        &["demo"],
        &["sample"],
        &["seed"],
        &["score"],
        &["convert"],
        &["prepare"],
        &["view"],
        &["bench"],
        &["eval"],
        &["eval", "coverage"],
        &["eval", "gap"],
        &["eval", "salsa"],
        &["lift"],
        &["lift", "index"],
        &["lift", "eval"],
        &["lift", "bench"],
    ];
    for c in commands {
        let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
            .args(c)
            .arg("--help")
            .output()
            .unwrap();
        let help = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{c:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let examples = help
            .split_once("Example")
            .map(|(_, rest)| rest)
            .unwrap_or_else(|| panic!("pairlift {} --help has no examples:\n{help}", c.join(" ")));
        assert!(
            examples.contains(&format!("pairlift {}", c.join(" "))),
            "pairlift {} --help: its examples do not show the command itself:\n{help}",
            c.join(" ")
        );
    }
}
