//! `list` and `get`: what the captures folder holds. Only finished folders
//! count — `<name>` (complete) and `<name>.failed`; staging folders are
//! work in progress and never listed.

use std::path::Path;

use serde_json::{json, Value};

use crate::error::Error;
use crate::manifest::{Manifest, Status};

/// Every finished capture, oldest first: name, status, created, frames,
/// and the error of a failed one.
pub fn list(out: &Path) -> Result<Vec<Value>, Error> {
    let entries = std::fs::read_dir(out).map_err(|e| Error::io("cannot read the captures folder", out, e))?;
    let mut names: Vec<String> = entries
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("capture-"))
        .collect();
    names.sort();
    Ok(names
        .iter()
        .map(|n| {
            let dir = out.join(n);
            match Manifest::read(&dir.join("manifest.json")) {
                // A folder without the `.failed` suffix is complete only if
                // its manifest says so.
                Ok(m) => json!({
                    "id": n,
                    "status": if m.status == Status::Complete && !n.ends_with(".failed") { "complete" } else { "failed" },
                    "created_utc": m.created_utc,
                    "frames": m.frames.len(),
                    "error": m.error,
                    "label": m.label,
                }),
                // Interrupted before its manifest: the journal's note.
                Err(_) => {
                    let note: Option<Value> = std::fs::read_to_string(dir.join("FAILED.json"))
                        .ok()
                        .and_then(|t| serde_json::from_str(&t).ok());
                    let error = note.map_or_else(|| json!("no readable manifest"), |v| v["error"].clone());
                    json!({"id": n, "status": "failed", "error": error})
                }
            }
        })
        .collect())
}

/// Deletes the finished capture `id` (one that [`list`] shows). It is
/// first renamed to a hidden `.deleting-<id>`, so no listing ever shows a
/// half-deleted capture, then removed.
pub fn delete(out: &Path, id: &str) -> Result<(), Error> {
    let listed = list(out)?.iter().any(|c| c["id"] == id);
    if !listed {
        return Err(Error::bad_input(
            id,
            "no finished capture of that name (list shows them; one still being shot or processed cannot be deleted)",
        ));
    }
    let (dir, gone) = (out.join(id), out.join(format!(".deleting-{id}")));
    std::fs::rename(&dir, &gone).map_err(|e| Error::io("cannot delete", &dir, e))?;
    std::fs::remove_dir_all(&gone).map_err(|e| Error::io("cannot remove", &gone, e))
}

/// Bytes under `dir`, its files' sizes summed (links not followed).
fn tree_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |d| {
        d.flatten()
            .map(|e| match e.file_type() {
                Ok(t) if t.is_dir() => tree_bytes(&e.path()),
                Ok(t) if t.is_file() => e.metadata().map_or(0, |m| m.len()),
                _ => 0,
            })
            .sum()
    })
}

/// The captures folder's room ([`crate::api::DiskStatus`]): free bytes
/// (`statvfs`: blocks available to the daemon), the finished captures
/// counted by name, and the mean size of the newest five complete ones.
/// Cheap enough for every `status`: it reads no manifest.
pub fn disk(out: &Path) -> Option<crate::api::DiskStatus> {
    let vfs = nix::sys::statvfs::statvfs(out).ok()?;
    let free_bytes = vfs.blocks_available().saturating_mul(vfs.fragment_size());
    let mut names: Vec<String> = std::fs::read_dir(out)
        .ok()?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("capture-"))
        .collect();
    names.sort();
    let newest: Vec<u64> = names
        .iter()
        .rev()
        .filter(|n| !n.ends_with(".failed"))
        .take(5)
        .map(|n| tree_bytes(&out.join(n)))
        .collect();
    let capture_bytes = (!newest.is_empty()).then(|| newest.iter().sum::<u64>() / newest.len() as u64);
    Some(crate::api::DiskStatus {
        free_bytes,
        captures: names.len(),
        capture_bytes,
        fit: capture_bytes.filter(|&b| b > 0).map(|b| free_bytes / b),
    })
}

/// One capture's manifest (as JSON), by its folder name, and its files
/// (sorted; a folder as `frames/`).
pub fn get(out: &Path, id: &str) -> Result<(Value, Vec<String>), Error> {
    if id.is_empty() || id.contains('/') || id.starts_with('.') {
        return Err(Error::bad_input(id, "not a capture name: use one that list returns"));
    }
    let path = out.join(id).join("manifest.json");
    if !path.exists() {
        return Err(Error::bad_input(id, "no such capture (list shows them)"));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io("cannot read", &path, e))?;
    let manifest =
        serde_json::from_str(&text).map_err(|e| Error::bad_input(&path, format!("unreadable manifest: {e}")))?;
    let dir = out.join(id);
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io("cannot read", &dir, e))?
        .flatten()
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().is_dir() {
                name + "/"
            } else {
                name
            }
        })
        .collect();
    files.sort();
    Ok((manifest, files))
}
