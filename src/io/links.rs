//! Symlink resolution for device paths (`/dev/lightprobe/cam-…`,
//! `/sys/class/video4linux/video0`).

use std::path::Path;

/// `path` with every symlink resolved, as `realpath(3)` does. (Written out
/// rather than `fs::canonicalize`: umockdev's `realpath` wrapper hands back
/// memory that glibc's `free` refuses, which aborts a test under it.)
pub fn resolve(path: &Path) -> std::io::Result<std::path::PathBuf> {
    use std::path::Component;
    let start = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()?.join(path)
    };
    let mut pending: Vec<std::ffi::OsString> = Vec::new();
    let push_all = |pending: &mut Vec<std::ffi::OsString>, p: &Path| {
        for c in p.components().rev() {
            match c {
                Component::Normal(n) => pending.push(n.to_os_string()),
                Component::ParentDir => pending.push("..".into()),
                _ => {}
            }
        }
    };
    push_all(&mut pending, &start);
    let mut out = std::path::PathBuf::from("/");
    let mut hops = 0;
    while let Some(c) = pending.pop() {
        if c == ".." {
            out.pop();
            continue;
        }
        let next = out.join(&c);
        if std::fs::symlink_metadata(&next)?.file_type().is_symlink() {
            hops += 1;
            if hops > 40 {
                return Err(std::io::Error::other("too many levels of symbolic links"));
            }
            let target = std::fs::read_link(&next)?;
            if target.is_absolute() {
                out = std::path::PathBuf::from("/");
            }
            push_all(&mut pending, &target);
        } else {
            out = next;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_as_canonicalize_does_and_refuses_loops() {
        let d = tempfile::tempdir().unwrap();
        let root = std::fs::canonicalize(d.path()).unwrap();
        let deep = root.join("devices/usb1/1-1/video4linux/video0");
        std::fs::create_dir_all(&deep).unwrap();
        std::fs::create_dir_all(root.join("class")).unwrap();
        // Relative, absolute, chained, and `..` after a link.
        std::os::unix::fs::symlink("../devices/usb1/1-1/video4linux/video0", root.join("class/video0")).unwrap();
        std::os::unix::fs::symlink(root.join("class/video0"), root.join("abs")).unwrap();
        std::os::unix::fs::symlink("abs", root.join("chain")).unwrap();
        for p in [
            "class/video0",
            "abs",
            "chain",
            "chain/../..",
            "class/./video0/../video0",
            "devices",
        ] {
            let p = root.join(p);
            assert_eq!(
                resolve(&p).unwrap(),
                std::fs::canonicalize(&p).unwrap(),
                "{}",
                p.display()
            );
        }
        std::os::unix::fs::symlink("loop", root.join("loop")).unwrap();
        assert!(resolve(&root.join("loop"))
            .unwrap_err()
            .to_string()
            .contains("symbolic links"));
        assert_eq!(
            resolve(&root.join("missing")).unwrap_err().kind(),
            std::io::ErrorKind::NotFound
        );
    }
}
