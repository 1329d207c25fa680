//! The layering rule of docs/ARCHITECTURE.md ("Layers"), checked on the source: a module of
//! `src/` may name (`use crate::…` or a `crate::…` path in code, comments excluded) only modules
//! of its own layer or of a layer below it. A new top-level module fails this test until it is
//! given a layer here and in ARCHITECTURE.md.

use std::path::Path;

/// Bottom to top. Modules on one line are one layer and may not import each other.
const LAYERS: &[&[&str]] = &[
    &["rng"],
    &["model"],
    &["linear"],
    &["engine"],
    &["output"],
    &["study"],
    &["control", "conveying_theory", "optimize"],
    &["cli"],
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// The names that follow `prefix` (`crate::`, `crate::study::`) on the code lines of `text`
/// (line comments, doc comments included, are skipped: an intra-doc link is not a dependency),
/// with line numbers; `prefix{a, b}` gives each name in the braces.
fn paths_after(text: &str, prefix: &str) -> Vec<(usize, String)> {
    let ident = |s: &str| -> String {
        s.trim()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let code = line.find("//").map_or(line, |i| &line[..i]);
        let mut rest = code;
        while let Some(i) = rest.find(prefix) {
            let after = &rest[i + prefix.len()..];
            let boundary =
                i == 0 || !rest[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_');
            if boundary {
                if let Some(inner) = after.strip_prefix('{') {
                    let inner = &inner[..inner.find('}').unwrap_or(inner.len())];
                    out.extend(
                        inner
                            .split(',')
                            .map(ident)
                            .filter(|m| !m.is_empty())
                            .map(|m| (n + 1, m)),
                    );
                } else if !ident(after).is_empty() {
                    out.push((n + 1, ident(after)));
                }
            }
            rest = after;
        }
    }
    out
}

/// The top-level modules named by `crate::X` paths on the code lines of `text`.
fn crate_paths(text: &str) -> Vec<(usize, String)> {
    paths_after(text, "crate::")
}

/// The module a file of `rel` (relative to a module's directory) belongs to: its first path
/// component, without `.rs`.
fn first_module(rel: &Path) -> &str {
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_str()
        .unwrap();
    first.trim_end_matches(".rs")
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn the_path_reader_finds_crate_paths_in_code_and_not_in_comments() {
    let text = "use crate::study::Study;\n/// see [`crate::cli::x`]\nlet a = crate::engine::Status::Ok; // crate::model\nnotcrate::output::x();";
    let found: Vec<String> = crate_paths(text).into_iter().map(|(_, m)| m).collect();
    assert_eq!(found, ["study", "engine"]);
}

#[test]
fn no_lower_layer_imports_a_higher_one() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mut violations = Vec::new();
    let mut unplaced = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let module = first_module(rel);
        if module == "lib" || module == "main" {
            continue;
        }
        let Some(me) = layer_of(module) else {
            unplaced.push(module.to_string());
            continue;
        };
        let text = std::fs::read_to_string(f).unwrap();
        for (line, other) in crate_paths(&text) {
            if other == module {
                continue;
            }
            match layer_of(&other) {
                Some(l) if l < me => {}
                _ => violations.push(format!(
                    "src/{}:{line}: `{module}` names `crate::{other}`",
                    rel.display()
                )),
            }
        }
    }
    unplaced.sort();
    unplaced.dedup();
    assert!(
        unplaced.is_empty(),
        "modules without a layer (add them to LAYERS and docs/ARCHITECTURE.md): {unplaced:?}"
    );
    assert!(
        violations.is_empty(),
        "imports against the layering:\n{}",
        violations.join("\n")
    );
    assert!(files.len() > 40, "read {} files only", files.len());
}

/// The command line's parser is the command line's business: the library's option enums get
/// their `clap::ValueEnum` in `src/cli/value_enums.rs`, so no module below `cli` (nor `lib.rs`)
/// mentions clap at all, not even in a comment.
#[test]
fn only_the_command_line_mentions_clap() {
    const TEMPORARY: &[&str] = &[];
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mut found = Vec::new();
    let mut exempt = 0;
    for f in &files {
        let rel = f
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if rel.starts_with("cli/") || rel == "main.rs" {
            continue;
        }
        if TEMPORARY
            .iter()
            .any(|t| rel == *t || (t.ends_with('/') && rel.starts_with(t)))
        {
            exempt += 1;
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            if line.contains("clap") {
                found.push(format!("src/{rel}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "clap outside src/cli/ (give the enum its ValueEnum in src/cli/value_enums.rs):\n{}",
        found.join("\n")
    );
    assert!(
        files.len() > 40 && exempt <= files.len() / 4,
        "read {} files, {exempt} exempt",
        files.len()
    );
}

/// The floors of `study/` (its module doc), bottom to top. A file of `src/study/` belongs to the
/// floor of its first path component (`record/journal.rs` to `record`); it may name (as
/// `crate::study::X`) only its own floor and the floors below. An item named at the layer's root
/// (`crate::study::Study`, `crate::study::Error`) is the bottom floor's, re-exported.
const STUDY_FLOORS: &[&[&str]] = &[
    &["definition", "error"],
    &["compute"],
    &["record"],
    &["figures"],
    &["report"],
    &["finish"],
    &["dir"],
    &["session", "merge", "estimate"],
];

fn study_floor(name: &str) -> Option<usize> {
    STUDY_FLOORS.iter().position(|f| f.contains(&name))
}

/// `crate::study::X` paths on the code lines of `text`: X as written (a floor, or an item).
fn study_paths(text: &str) -> Vec<(usize, String)> {
    paths_after(text, "crate::study::")
}

#[test]
fn the_study_path_reader_sees_floors_items_and_braces() {
    let text = "use crate::study::record::journal::Journal;\nuse crate::study::{Study, figures};\n// crate::study::session\nlet e: crate::study::Error;";
    let found: Vec<String> = study_paths(text).into_iter().map(|(_, m)| m).collect();
    assert_eq!(found, ["record", "Study", "figures", "Error"]);
}

#[test]
fn no_floor_of_study_names_a_floor_above_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/study");
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    files.sort();
    let mut violations = Vec::new();
    let mut unplaced = Vec::new();
    let mut floors_seen = std::collections::BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap();
        let module = first_module(rel);
        if module == "mod" {
            continue; // the layer's root: its module list and re-exports
        }
        let Some(me) = study_floor(module) else {
            unplaced.push(module.to_string());
            continue;
        };
        floors_seen.insert(me);
        let text = std::fs::read_to_string(f).unwrap();
        // A test module may use anything of the layer: the rule is about the code it ships.
        let code = text.split("#[cfg(test)]").next().unwrap();
        for (line, name) in study_paths(code) {
            let other = if name.starts_with(|c: char| c.is_ascii_uppercase())
                || study_floor(&name).is_none()
            {
                study_floor("definition") // an item re-exported at the root
            } else {
                study_floor(&name)
            };
            if other.is_some_and(|o| o > me) {
                violations.push(format!(
                    "src/study/{}:{line}: floor `{module}` names `crate::study::{name}`, a floor above it",
                    rel.display()
                ));
            }
        }
    }
    unplaced.sort();
    unplaced.dedup();
    assert!(
        unplaced.is_empty(),
        "study modules without a floor (add them to STUDY_FLOORS and src/study/mod.rs's doc): {unplaced:?}"
    );
    assert!(
        violations.is_empty(),
        "imports against study's floors:\n{}",
        violations.join("\n")
    );
    assert_eq!(
        floors_seen.len(),
        STUDY_FLOORS.len(),
        "every floor has files"
    );
}
