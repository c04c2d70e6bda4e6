//! The report every `lightprobe bench` command writes beside its plots:
//! `report.md`, stamped with the commit it measured (and whether the tree
//! had uncommitted changes), the date, the machine's core count, the table
//! the command printed, and links to the PNG plots in the same folder. The
//! docs quote these reports, with their commit.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::Error;
use crate::io::atomic::write_atomic;

/// The commit of the source tree this binary was built from: `git
/// rev-parse --short HEAD` in the crate's folder, with `-dirty` when the
/// tree has uncommitted changes; `unknown` outside a git checkout.
pub fn commit() -> String {
    let dir = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "--short", "HEAD"]) {
        Some(head) if !head.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{head}-dirty")
            } else {
                head
            }
        }
        _ => "unknown".to_string(),
    }
}

/// Writes `dir/report.md` (atomically): a title, the stamp, `table` (the
/// Markdown the command printed) and an image link for each PNG in `dir`.
/// Returns its path.
pub fn write_report(dir: &Path, title: &str, table: &str) -> Result<PathBuf, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let mut plots: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::io("cannot list", dir, e))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    plots.sort();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut md = format!(
        "# {title}\n\nMeasured at commit `{}`, {} UTC, on {cores} cores.\n\n{}\n",
        commit(),
        crate::manifest::iso8601(std::time::SystemTime::now()),
        table.trim_end()
    );
    for p in &plots {
        md.push_str(&format!("\n![{p}]({p})\n"));
    }
    let path = dir.join("report.md");
    write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_is_stamped_and_links_its_plots() {
        let dir = std::env::temp_dir().join(format!("lightprobe-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("b.png"), b"x").unwrap();
        std::fs::write(dir.join("a.png"), b"x").unwrap();
        let path = write_report(&dir, "Bench", "| a | b |\n|---|---|\n| 1 | 2 |\n").unwrap();
        let md = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let c = commit();
        assert!(md.contains(&format!("commit `{c}`")), "{md}");
        // In a git checkout the stamp is a real hash; elsewhere it says so.
        if Path::new(env!("CARGO_MANIFEST_DIR")).join(".git").exists() {
            assert!(c.len() >= 7 && c != "unknown", "{c}");
        } else {
            assert_eq!(c, "unknown");
        }
        assert!(md.contains("| 1 | 2 |"));
        let a = md.find("![a.png](a.png)").unwrap();
        let b = md.find("![b.png](b.png)").unwrap();
        assert!(a < b, "plots in name order: {md}");
    }
}
