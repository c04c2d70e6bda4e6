//! The server's record: one JSON object per line, what each frame really
//! was and every event on the device (attach, commit, control writes, stream
//! off, USB reset, detach), stamped on `CLOCK_MONOTONIC`, the clock V4L2
//! stamps buffers on. Tests score against it; the pipeline never reads it.
//!
//! A frame line: `{"event":"frame","stream":S,"seq":K,"sim_seq":N,
//! "exposure_us":E,"gain":G,"brightness":B,"flicker":F,"sent_us":T0,
//! "done_us":T1,"complete":true}`. `seq` counts the frames sent since the
//! commit, as `uvcvideo` numbers its buffers (`V4L2 sequence`), `sent_us` is
//! when the first payload left, `complete` whether the whole frame did.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Mutex;

use crate::camera::video::monotonic_now;

/// A JSON-lines record file (or none).
pub struct Record {
    file: Mutex<Option<BufWriter<File>>>,
}

impl Record {
    /// Records into `path` (created or truncated), or nowhere.
    pub fn create(path: Option<&Path>) -> std::io::Result<Record> {
        let file = path.map(File::create).transpose()?.map(BufWriter::new);
        Ok(Record { file: Mutex::new(file) })
    }

    /// Microseconds on `CLOCK_MONOTONIC`.
    pub fn now_us() -> u64 {
        monotonic_now().as_micros() as u64
    }

    /// Appends `{"event": kind, "at_us": now, ...fields}` and flushes it, so
    /// a reader sees every line that happened.
    pub fn event(&self, kind: &str, fields: serde_json::Value) {
        let mut line = serde_json::json!({ "event": kind, "at_us": Self::now_us() });
        if let (Some(obj), serde_json::Value::Object(more)) = (line.as_object_mut(), fields) {
            obj.extend(more);
        }
        let mut file = self.file.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(f) = file.as_mut() {
            // A record that cannot be written must not stop the camera.
            let _ = writeln!(f, "{line}").and_then(|()| f.flush());
        }
    }
}
