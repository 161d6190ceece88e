//! The machine's memory, and the check made before a large allocation: a request that cannot
//! fit is refused with its estimate instead of aborting ("memory allocation failed") or being
//! killed by the kernel's OOM killer part-way through.

use anyhow::{Result, bail};

/// Bytes of memory the machine has (MemTotal) and can give now (MemAvailable), from a
/// `/proc/meminfo` text. Hand-written (a dozen lines) rather than a crate such as sysinfo,
/// which would add a dependency tree for two numbers; `None` where the fields are missing.
pub fn parse_meminfo(text: &str) -> Option<(u64, u64)> {
    let field = |name: &str| {
        text.lines().find_map(|l| {
            let rest = l.strip_prefix(name)?.strip_prefix(':')?.trim();
            let kb = rest.strip_suffix("kB").unwrap_or(rest).trim();
            kb.parse::<u64>().ok().map(|k| k * 1024)
        })
    };
    Some((field("MemTotal")?, field("MemAvailable")?))
}

/// The machine's (total, available) memory in bytes; `None` where it cannot be read (not
/// Linux): then no check is made.
pub fn machine() -> Option<(u64, u64)> {
    parse_meminfo(&std::fs::read_to_string("/proc/meminfo").ok()?)
}

fn gb(b: f64) -> String {
    format!("{:.1} GB", b / 1e9)
}

/// Refuses `what` (a description naming the flags) when its estimated `bytes` exceed the
/// machine's available memory.
pub fn check(what: &str, bytes: f64) -> Result<()> {
    check_against(what, bytes, machine())
}

fn check_against(what: &str, bytes: f64, mem: Option<(u64, u64)>) -> Result<()> {
    if let Some((total, available)) = mem
        && bytes > available as f64
    {
        bail!(
            "{what} needs about {} of memory; this machine has {} available ({} in all): ask \
             for less",
            gb(bytes),
            gb(available as f64),
            gb(total as f64)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MEMINFO: &str = "MemTotal:       24576000 kB\nMemFree:        20000000 kB\n\
                           MemAvailable:   22000000 kB\nBuffers:          100 kB\n";

    #[test]
    fn meminfo_fields_are_read_in_bytes() {
        assert_eq!(
            parse_meminfo(MEMINFO),
            Some((24_576_000 * 1024, 22_000_000 * 1024))
        );
        assert_eq!(parse_meminfo("MemTotal: 5 kB\n"), None);
        assert_eq!(parse_meminfo(""), None);
    }

    #[test]
    fn a_request_above_the_available_memory_is_refused_with_both_numbers() {
        let mem = parse_meminfo(MEMINFO);
        assert!(check_against("x", 1e9, mem).is_ok());
        let e = check_against("--chains 100000000", 304e9, mem)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("304.0 GB") && e.contains("22.5 GB available"),
            "{e}"
        );
        assert!(check_against("x", 1e30, None).is_ok());
    }

    #[test]
    fn this_machine_reports_its_memory_on_linux() {
        if cfg!(target_os = "linux") {
            let (total, available) = machine().expect("/proc/meminfo");
            assert!(total >= available && available > 0);
        }
    }
}
