//! Crash safety for the captures folder. A capture is built as
//! `.staging-<name>` and renamed to `<name>` only once its manifest says
//! `complete` (`capture.rs`); a failed one becomes `<name>.failed`. So the
//! folder itself is the journal: after a `kill -9` or a power loss, what is
//! left half-written is a staging folder, never a complete-looking one. At
//! start [`recover`] marks each such folder failed — its manifest rewritten
//! (atomically) as `failed` with the reason, the folder renamed to
//! `<name>.failed`, its frames kept for forensics — so nothing is lost and
//! nothing half-written is ever listed as complete. (Resuming a bracket is
//! not attempted: the light may have changed since.)

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::manifest::{Manifest, Status};

/// What [`recover`] did with one staging folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Recovered {
    /// The folder it is now.
    pub dir: PathBuf,
    /// Whether a manifest was there to rewrite (else a minimal note).
    pub had_manifest: bool,
}

/// Marks every `.staging-*` folder under `out` failed (see the module).
pub fn recover(out: &Path) -> Result<Vec<Recovered>, Error> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(Vec::new());
    };
    let mut done = Vec::new();
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(base) = name.strip_prefix(".staging-") else {
            continue;
        };
        if !path.is_dir() {
            continue;
        }
        let reason =
            "interrupted: the daemon stopped mid-capture (crash, kill or power loss); marked failed at restart";
        let manifest = path.join("manifest.json");
        let had_manifest = match Manifest::read(&manifest) {
            Ok(mut m) => {
                m.status = Status::Failed;
                m.error = Some(reason.into());
                m.write(&path)?;
                true
            }
            Err(_) => {
                let note = serde_json::json!({ "status": "failed", "error": reason });
                crate::io::atomic::write_atomic(&path.join("FAILED.json"), note.to_string().as_bytes())?;
                false
            }
        };
        let mut target = out.join(format!("{base}.failed"));
        let mut k = 1;
        while target.exists() {
            k += 1;
            target = out.join(format!("{base}-{k}.failed"));
        }
        std::fs::rename(&path, &target).map_err(|e| Error::io("cannot mark failed", &path, e))?;
        tracing::warn!("recovered {} as {}", path.display(), target.display());
        done.push(Recovered {
            dir: target,
            had_manifest,
        });
    }
    Ok(done)
}
