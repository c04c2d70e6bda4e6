//! House rules that a reader relies on: every relative link in the README
//! and `docs/` resolves, and nothing the tests or tools read lives outside
//! the repository (a fresh clone has nothing beside it).

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Markdown pages a newcomer reads: the README and everything in `docs/`.
fn pages() -> Vec<PathBuf> {
    let mut out = vec![root().join("README.md")];
    if let Ok(dir) = std::fs::read_dir(root().join("docs")) {
        let mut docs: Vec<PathBuf> = dir
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "md"))
            .collect();
        docs.sort();
        out.extend(docs);
    }
    out
}

/// The targets of the inline links `[text](target)` in a Markdown page,
/// outside fenced code blocks and code spans.
fn link_targets(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut fenced = false;
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        // Drop code spans, whose brackets are not links.
        let mut text = String::new();
        let mut in_code = false;
        for c in line.chars() {
            if c == '`' {
                in_code = !in_code;
            } else if !in_code {
                text.push(c);
            }
        }
        let mut rest = text.as_str();
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let Some(end) = after.find(')') else { break };
            out.push(after[..end].trim().to_string());
            rest = &after[end..];
        }
    }
    out
}

/// Whether `target`, relative to `page`, names a file or folder in the
/// repository (a `#anchor` must then name a heading of that page).
fn resolves(page: &Path, target: &str) -> Result<(), String> {
    if target.contains("://") || target.starts_with("mailto:") {
        return Ok(());
    }
    let (file, anchor) = match target.split_once('#') {
        Some((f, a)) => (f, Some(a)),
        None => (target, None),
    };
    let path = if file.is_empty() {
        page.to_path_buf()
    } else {
        page.parent().unwrap().join(file)
    };
    if !path.exists() {
        return Err(format!("{target}: no such file"));
    }
    let canonical = path.canonicalize().unwrap();
    if !canonical.starts_with(root().canonicalize().unwrap()) {
        return Err(format!("{target}: outside the repository"));
    }
    if let Some(anchor) = anchor {
        if path.extension().is_some_and(|x| x == "md") {
            let text = std::fs::read_to_string(&path).unwrap();
            let found = text
                .lines()
                .filter(|l| l.starts_with('#'))
                .map(|l| github_anchor(l.trim_start_matches('#').trim()))
                .any(|a| a == anchor);
            if !found {
                return Err(format!("{target}: no heading with anchor #{anchor}"));
            }
        }
    }
    Ok(())
}

/// GitHub's heading anchor: lower case, spaces to `-`, punctuation dropped.
fn github_anchor(heading: &str) -> String {
    heading
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

#[test]
fn every_relative_link_in_the_readme_and_docs_resolves() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for page in pages() {
        let md = std::fs::read_to_string(&page).unwrap();
        for target in link_targets(&md) {
            checked += 1;
            if let Err(e) = resolves(&page, &target) {
                broken.push(format!("{}: {e}", page.strip_prefix(root()).unwrap().display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    assert!(checked > 0, "no links found: the checker read nothing");
}

#[test]
fn the_link_checker_catches_a_broken_link() {
    let page = root().join("README.md");
    let md = "See [the docs](docs/no-such-page.md), `[not](a-link)` and\n```\n[nor](this)\n```\n[ok](README.md)";
    let targets = link_targets(md);
    assert_eq!(targets, vec!["docs/no-such-page.md", "README.md"]);
    assert!(resolves(&page, "docs/no-such-page.md").is_err());
    assert!(resolves(&page, "README.md").is_ok());
    assert!(resolves(&page, "../README.md").is_err(), "outside the repository");
    assert!(resolves(&page, "#quick-start").is_ok());
    assert!(resolves(&page, "#no-such-heading").is_err());
}

/// Files under `dir` (recursively) whose text names `needle`.
fn files_naming(dir: &Path, needle: &str) -> Vec<String> {
    let skipped = |p: &Path| {
        p.strip_prefix(dir)
            .unwrap()
            .components()
            .any(|c| ["data", "venv", "__pycache__"].iter().any(|s| c.as_os_str() == *s))
    };
    crate::common::files_under(dir)
        .into_iter()
        .filter(|p| !skipped(p) && *p != root().join(file!()))
        .filter(|p| std::fs::read_to_string(p).is_ok_and(|text| text.contains(needle)))
        .map(|p| p.strip_prefix(root()).unwrap().display().to_string())
        .collect()
}

#[test]
fn nothing_reads_data_from_outside_the_repository() {
    // A fresh clone has nothing beside it: the tests' real data is in
    // tests/data/ (provenance in its README).
    let needle = ["..", "shared"].join("/");
    let mut found = Vec::new();
    for dir in ["src", "tests", "tools", "configs", "benches", ".ci"] {
        found.extend(files_naming(&root().join(dir), &needle));
    }
    assert!(found.is_empty(), "files that reach outside the repository: {found:?}");
    assert!(root().join("tests/data/README.md").exists());
}
