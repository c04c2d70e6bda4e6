//! The stage order of `src/lib.rs`, as a test: every module of the library
//! may use only the modules before it in [`ORDER`], and no pipeline stage
//! imports the simulator (`camera::sim`) outside its tests (but for the
//! simulator's GPU half, [`SIM_GPU_HALF`]).
//!
//! The checker reads the source as text: it strips comments, strings and
//! character literals, then resolves every path that starts at the crate
//! root — `use crate::…` trees (grouped or not), inline `crate::x::…` paths
//! and `super::` chains that climb to the root — to the top-level module it
//! names. The planted-violation tests below prove that it can fail.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The crate's top-level modules in stage order (the order written in
/// `src/lib.rs`): a module may use only modules before it.
const ORDER: &[&str] = &[
    // the ground
    "error", "units", "rng", "linalg", "stats", "geom", "image", "envmap", "api", // files and records
    "io", "plot", "manifest", // the stages
    "shutter", "camera", "bracket", "hdr", "calib", "track", "probe", "illum", "render",
    // what describes and drives them
    "config", "capture", "bench", "service",
];

/// Modules that may know the simulator (`camera::sim`) outside their tests:
/// the camera stage itself, the configuration that describes it, and the
/// layers that choose a camera.
const KNOWS_SIM: &[&str] = &["camera", "config", "capture", "bench", "service"];

/// The one folder outside [`KNOWS_SIM`] that may import the simulator: the
/// simulated HMD rendered on the GPU (`render::simhmd`) is the simulator's
/// GPU half — it traces `camera::sim`'s scene and sensor with wgpu, which
/// `camera` (upstream of `render`) cannot use — and hands the loop only a
/// `VideoSource`. The rest of `render` keeps the rule.
const SIM_GPU_HALF: &str = "render/simhmd/";

/// The HMD profile's reader, which describes the simulated HMD's `[sim]`
/// keys (`camera::sim::hmd::SimHmdParams`) as `config` describes a capture
/// config's `[sim]`. The live loop is handed the profile without them
/// (`LiveLoop::new` drops `sim`), so it cannot read the truth.
const SIM_PROFILE: &str = "render/hmd.rs";

/// Whether the file at `rel` (under `src/`) may import `camera::sim`.
fn may_know_sim(from: &str, rel: &Path) -> bool {
    KNOWS_SIM.contains(&from) || rel.starts_with(SIM_GPU_HALF) || rel == Path::new(SIM_PROFILE)
}

/// One offence: a reference from `file` (module `from`) to module `to`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Offence {
    from: String,
    to: String,
    file: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    PathSep,
    Punct(char),
}

/// Tokens of Rust source, without comments, strings, char literals,
/// lifetimes and numbers (what cannot name a module).
fn tokens(src: &str) -> Vec<Tok> {
    let b: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let n = b.len();
    while i < n {
        let c = b[i];
        if c == '/' && i + 1 < n && b[i + 1] == '/' {
            while i < n && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && i + 1 < n && b[i + 1] == '*' {
            let mut depth = 0;
            while i < n {
                if b[i] == '/' && i + 1 < n && b[i + 1] == '*' {
                    depth += 1;
                    i += 2;
                } else if b[i] == '*' && i + 1 < n && b[i + 1] == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == 'r' && i + 1 < n && (b[i + 1] == '"' || (b[i + 1] == '#' && raw_string_start(&b, i + 1))) {
            // raw string r#"…"#
            let mut j = i + 1;
            let mut hashes = 0;
            while b[j] == '#' {
                hashes += 1;
                j += 1;
            }
            j += 1;
            loop {
                if j >= n {
                    break;
                }
                if b[j] == '"' && (0..hashes).all(|k| j + 1 + k < n && b[j + 1 + k] == '#') {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            i = j;
        } else if c == '"' {
            i += 1;
            while i < n && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
        } else if c == '\'' {
            // a char literal ('x', '\n', '\u{..}') or a lifetime ('a)
            if i + 2 < n && b[i + 1] == '\\' {
                i += 2;
                while i < n && b[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if i + 2 < n && b[i + 2] == '\'' {
                i += 3;
            } else {
                i += 1;
                while i < n && (b[i].is_alphanumeric() || b[i] == '_') {
                    i += 1;
                }
            }
        } else if c.is_alphabetic() || c == '_' {
            let s = i;
            while i < n && (b[i].is_alphanumeric() || b[i] == '_') {
                i += 1;
            }
            let word: String = b[s..i].iter().collect();
            // byte strings and raw idents: b"…", br"…", r#ident
            if (word == "b" || word == "br") && i < n && (b[i] == '"' || b[i] == '\'' || b[i] == '#') {
                continue;
            }
            out.push(Tok::Ident(word));
        } else if c.is_ascii_digit() {
            while i < n && (b[i].is_alphanumeric() || b[i] == '_' || b[i] == '.') {
                i += 1;
            }
        } else if c == ':' && i + 1 < n && b[i + 1] == ':' {
            out.push(Tok::PathSep);
            i += 2;
        } else {
            if !c.is_whitespace() {
                out.push(Tok::Punct(c));
            }
            i += 1;
        }
    }
    out
}

fn raw_string_start(b: &[char], mut j: usize) -> bool {
    while j < b.len() && b[j] == '#' {
        j += 1;
    }
    j < b.len() && b[j] == '"'
}

/// Parses a path (tree) starting at `toks[i]` (just after its root segment
/// and `::`); pushes each full path, rooted at the crate, onto `out`.
/// Returns the index after the path.
fn path_tree(toks: &[Tok], mut i: usize, prefix: &[String], out: &mut Vec<Vec<String>>) -> usize {
    let mut path = prefix.to_vec();
    loop {
        match toks.get(i) {
            Some(Tok::Ident(s)) => {
                path.push(s.clone());
                i += 1;
                if toks.get(i) == Some(&Tok::PathSep) {
                    i += 1;
                    continue;
                }
                out.push(path);
                return i;
            }
            Some(Tok::Punct('{')) => {
                i += 1;
                loop {
                    match toks.get(i) {
                        Some(Tok::Punct('}')) => return i + 1,
                        Some(Tok::Punct(',')) => i += 1,
                        Some(Tok::Ident(s)) if s == "self" => {
                            out.push(path.clone());
                            i += 1;
                        }
                        Some(Tok::Ident(_)) | Some(Tok::Punct('{')) => {
                            i = path_tree(toks, i, &path, out);
                            // skip `as alias`
                            if let Some(Tok::Ident(a)) = toks.get(i) {
                                if a == "as" {
                                    i += 2;
                                }
                            }
                        }
                        Some(_) => i += 1,
                        None => return i,
                    }
                }
            }
            _ => {
                if path.len() > prefix.len() {
                    out.push(path);
                }
                return i;
            }
        }
    }
}

/// The module path of a source file relative to `src/`
/// (`hdr/merge.rs` → `["hdr", "merge"]`, `hdr/mod.rs` → `["hdr"]`).
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

/// Whether a whole file is test code (`tests.rs`, `*_tests.rs`, under `tests/`).
fn is_test_file(rel: &Path) -> bool {
    let name = rel
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    name == "tests.rs" || name.ends_with("_tests.rs") || rel.iter().any(|p| p == "tests")
}

/// Every crate-rooted path in one file, with whether it sits in test code.
fn crate_paths(rel: &Path, src: &str) -> Vec<(Vec<String>, bool)> {
    let toks = tokens(src);
    let file_depth = module_path(rel).len();
    let file_is_test = is_test_file(rel);
    // Scopes: (is an inline `mod`, is test code).
    let mut scopes: Vec<(bool, bool)> = Vec::new();
    let mut pending_test = false;
    let mut pending_mod = false;
    let mut out = Vec::new();
    let mut i = 0;
    while i < toks.len() {
        let in_test = file_is_test || scopes.iter().any(|s| s.1);
        let inline_mods = scopes.iter().filter(|s| s.0).count();
        match &toks[i] {
            Tok::Punct('#') => {
                // #[cfg(test)]
                let attr: Vec<&Tok> = toks[i..(i + 7).min(toks.len())].iter().collect();
                if attr.len() == 7
                    && attr[1] == &Tok::Punct('[')
                    && attr[2] == &Tok::Ident("cfg".into())
                    && attr[4] == &Tok::Ident("test".into())
                {
                    pending_test = true;
                }
                i += 1;
            }
            Tok::Ident(s) if s == "mod" => {
                pending_mod = true;
                i += 1;
            }
            Tok::Punct('{') => {
                scopes.push((pending_mod, pending_test));
                pending_mod = false;
                pending_test = false;
                i += 1;
            }
            Tok::Punct('}') => {
                scopes.pop();
                i += 1;
            }
            Tok::Punct(';') => {
                pending_mod = false;
                pending_test = false;
                i += 1;
            }
            Tok::Ident(s) if s == "crate" && toks.get(i + 1) == Some(&Tok::PathSep) => {
                // `pub(crate)` never has `::` after it.
                let mut paths = Vec::new();
                i = path_tree(&toks, i + 2, &[], &mut paths);
                out.extend(paths.into_iter().map(|p| (p, in_test)));
            }
            Tok::Ident(s) if s == "super" && toks.get(i + 1) == Some(&Tok::PathSep) => {
                let mut k = 0;
                let mut j = i;
                while toks.get(j) == Some(&Tok::Ident("super".into())) && toks.get(j + 1) == Some(&Tok::PathSep) {
                    k += 1;
                    j += 2;
                }
                let depth = file_depth + inline_mods;
                let mut paths = Vec::new();
                i = path_tree(&toks, j, &[], &mut paths);
                if k >= depth {
                    // climbs to the crate root: the next segment is a top-level module
                    out.extend(paths.into_iter().map(|p| (p, in_test)));
                }
            }
            _ => i += 1,
        }
    }
    out
}

/// The offences in a tree of `(path relative to src/, source)`.
fn offences(files: &[(PathBuf, String)]) -> (Vec<Offence>, Vec<Offence>) {
    let rank = |m: &str| ORDER.iter().position(|o| *o == m);
    let mut upward = BTreeSet::new();
    let mut sim = BTreeSet::new();
    for (rel, src) in files {
        let from = module_path(rel).first().cloned().unwrap_or_default();
        if from.is_empty() || rel.starts_with("bin") {
            continue;
        }
        for (path, in_test) in crate_paths(rel, src) {
            let to = &path[0];
            if let (Some(a), Some(b)) = (rank(&from), rank(to)) {
                if b >= a && *to != from {
                    upward.insert(Offence {
                        from: from.clone(),
                        to: to.clone(),
                        file: rel.display().to_string(),
                    });
                }
            }
            if !in_test && path.len() >= 2 && path[0] == "camera" && path[1] == "sim" && !may_know_sim(&from, rel) {
                sim.insert(Offence {
                    from: from.clone(),
                    to: "camera::sim".into(),
                    file: rel.display().to_string(),
                });
            }
        }
    }
    (upward.into_iter().collect(), sim.into_iter().collect())
}

fn read_src() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    crate::common::files_under(&root)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x == "rs"))
        .map(|p| {
            (
                p.strip_prefix(&root).unwrap().to_path_buf(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect()
}

/// Every top-level module `src/lib.rs` declares.
fn declared_modules() -> Vec<String> {
    let lib = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    lib.lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("pub mod ")
                .or_else(|| l.trim().strip_prefix("mod "))
        })
        .map(|m| m.trim_end_matches(';').trim().to_string())
        .collect()
}

#[test]
fn every_module_is_in_the_stage_order() {
    let missing: Vec<String> = declared_modules()
        .into_iter()
        .filter(|m| !ORDER.contains(&m.as_str()))
        .collect();
    assert!(
        missing.is_empty(),
        "modules missing from ORDER (add them where they belong): {missing:?}"
    );
}

#[test]
fn the_crate_follows_its_stage_order() {
    let (upward, sim) = offences(&read_src());
    assert!(
        upward.is_empty(),
        "imports against the stage order of src/lib.rs: {upward:#?}"
    );
    assert!(
        sim.is_empty(),
        "stages importing the simulator (camera::sim) outside tests: {sim:#?}"
    );
}

/// The real tree plus one planted file.
fn with_planted(rel: &str, src: &str) -> Vec<(PathBuf, String)> {
    let mut files = read_src();
    files.push((PathBuf::from(rel), src.to_string()));
    files
}

fn planted_offences(rel: &str, src: &str) -> (Vec<Offence>, Vec<Offence>) {
    let (up, sim) = offences(&with_planted(rel, src));
    (
        up.into_iter().filter(|o| o.file == rel).collect(),
        sim.into_iter().filter(|o| o.file == rel).collect(),
    )
}

#[test]
fn a_planted_upward_import_is_caught_in_every_form() {
    let cases = [
        "use crate::render::Renderer;",
        "use crate::{units::Seconds, render::gpu::Gpu};",
        "use crate::{\n    units,\n    render::{self, gpu},\n};",
        "fn f() { let _ = crate::render::gpu::probe(); }",
        "fn f() { let _ = super::super::super::render::gpu::probe(); }",
        "pub(crate) fn g() {}\nmod inner { use super::super::super::super::render::X; }",
    ];
    for src in cases {
        let (up, _) = planted_offences("io/planted/deep.rs", src);
        assert!(
            up.iter().any(|o| o.from == "io" && o.to == "render"),
            "not caught: {src:?} → {up:?}"
        );
    }
    // A downward import, a string or a comment naming an upstream path is fine.
    for src in [
        "use crate::units::Seconds;",
        "// use crate::render::Renderer;",
        "const S: &str = \"crate::render::x\";",
        "fn f() { let _ = super::exr::read(); }",
    ] {
        let (up, _) = planted_offences("io/planted/deep.rs", src);
        assert!(up.is_empty(), "false positive: {src:?} → {up:?}");
    }
}

#[test]
fn a_planted_simulator_import_is_caught_outside_tests_only() {
    let (_, sim) = planted_offences("illum/planted.rs", "use crate::camera::{sim::scene::Scene, Frame};");
    assert_eq!(sim.len(), 1, "{sim:?}");
    let (_, sim) = planted_offences(
        "illum/planted.rs",
        "#[cfg(test)]\nmod tests {\n    use crate::camera::sim::Scene;\n}\n",
    );
    assert!(sim.is_empty(), "a test module may score against the simulator: {sim:?}");
    let (_, sim) = planted_offences("illum/planted_tests.rs", "use crate::camera::sim::Scene;");
    assert!(sim.is_empty(), "{sim:?}");
    let (_, sim) = planted_offences("capture/planted.rs", "use crate::camera::sim::Scene;");
    assert!(sim.is_empty(), "capture chooses the camera: {sim:?}");
    // The simulator's GPU half may; the rest of render may not.
    let (_, sim) = planted_offences("render/simhmd/planted.rs", "use crate::camera::sim::hmd::SimHmd;");
    assert!(sim.is_empty(), "render::simhmd is the simulator on the GPU: {sim:?}");
    for rel in [
        "render/planted.rs",
        "render/simhmd_planted.rs",
        "render/shade/simhmd/x.rs",
    ] {
        let (_, sim) = planted_offences(rel, "use crate::camera::sim::hmd::SimHmd;");
        assert_eq!(sim.len(), 1, "{rel}: {sim:?}");
    }
}

#[test]
fn no_module_is_mounted_with_a_path_attribute() {
    let mounted: Vec<String> = read_src()
        .into_iter()
        .filter(|(_, s)| s.lines().any(|l| l.trim_start().starts_with("#[path")))
        .map(|(p, _)| p.display().to_string())
        .collect();
    assert!(mounted.is_empty(), "use folders, not #[path]: {mounted:?}");
}
