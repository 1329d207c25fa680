//! The one ownership rule of every output directory: which files in it are vibromap's, so that
//! `--force`, a rerun and the sweep of a killed run's leftovers touch those and nothing else (a
//! user's notes in `plots/` or `chunks/` stay where they are), and which kinds of output may
//! share a directory (none: [`claim`]).
//!
//! Each writer declares the files it writes as an [`Owned`] next to the code that writes them
//! (`study::finish`, `study::figures::designs`, `study::figures::slice`, `control::lookup`, `control::scenario`,
//! the conveying chart); this module knows only the kinds' marker files ([`OutputKind`]) and
//! the two namings every writer shares:
//! - atomic writes ([`crate::output::results::write_atomic`]) go through `.NAME.tmp` beside the
//!   target;
//! - plots go through `STEM.partial-PID.svg|png` ([`crate::output::plot`]).
//!
//! A temporary or partial file of these namings outlives its process only when the process was
//! killed (SIGKILL, power loss) between writing it and renaming it; the next run that works on
//! the directory removes it ([`Owned::sweep`]).

use std::path::Path;

/// The page `study`, `merge`, `lookup`, `scenario` and `vibromap report` write into an output
/// directory (one of each writer's files).
pub const REPORT_FILE: &str = "report.html";

/// `STEM.partial-PID.svg` / `.png`: a plot being drawn by process PID.
/// `PREFIX` + at least `min_digits` decimal digits + `SUFFIX` (`chunk-000012.csv`, `gen-0003`,
/// `design-2`): the numbered names a writer owns.
pub fn is_numbered(name: &str, prefix: &str, min_digits: usize, suffix: &str) -> bool {
    name.strip_prefix(prefix)
        .and_then(|n| n.strip_suffix(suffix))
        .is_some_and(|n| n.len() >= min_digits.max(1) && n.bytes().all(|b| b.is_ascii_digit()))
}

pub fn is_partial_plot(name: &str) -> bool {
    let Some(stem) = name
        .strip_suffix(".svg")
        .or_else(|| name.strip_suffix(".png"))
    else {
        return false;
    };
    match stem.rsplit_once(".partial-") {
        Some((base, pid)) => {
            !base.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        }
        None => false,
    }
}

/// `.NAME.tmp` where `own(NAME)`: the temporary of an atomic write of one of our files.
pub fn is_atomic_tmp(name: &str, own: impl Fn(&str) -> bool) -> bool {
    name.strip_prefix('.')
        .and_then(|n| n.strip_suffix(".tmp"))
        .is_some_and(own)
}

/// A rendered figure (`.svg` or `.png`) whose stem satisfies `stem_ok`.
pub fn is_figure(name: &str, stem_ok: impl Fn(&str) -> bool) -> bool {
    name.strip_suffix(".svg")
        .or_else(|| name.strip_suffix(".png"))
        .is_some_and(stem_ok)
}

/// What one writer owns in its output directory: the names it writes at the top, and what it
/// owns in each sub-directory it writes into. Each writer declares its own `Owned` next to the
/// code that writes those files (`study::finish`, `control::scenario`, `control::lookup`, …);
/// this module owns the rule that uses them: a `--force` or a rerun removes exactly the files
/// their writer declares, with the temporaries and partial plots of those names, and nothing of
/// a user's.
pub struct Owned {
    /// The top-level file names this writer writes.
    pub files: fn(&str) -> bool,
    /// The sub-directories it writes into, and what it owns there.
    pub dirs: fn(&str) -> Option<&'static Owned>,
}

/// An `Owned::dirs` for a writer that has no sub-directory.
pub fn no_dirs(_: &str) -> Option<&'static Owned> {
    None
}

/// `STEM.partial-PID.EXT` → `STEM.EXT`: the final name of a plot being drawn.
fn partial_target(name: &str) -> Option<String> {
    if !is_partial_plot(name) {
        return None;
    }
    let (stem, ext) = name.rsplit_once('.')?;
    let (base, _) = stem.rsplit_once(".partial-")?;
    Some(format!("{base}.{ext}"))
}

/// Why a directory could not be cleared: the file (or directory) that would not go.
#[derive(Debug)]
pub struct ClearError {
    pub path: std::path::PathBuf,
    pub err: std::io::Error,
}

impl std::fmt::Display for ClearError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot remove {}: {}", self.path.display(), self.err)
    }
}

impl std::error::Error for ClearError {}

impl Owned {
    /// A file this writer wrote under this name, or the leftover of one (an atomic write's
    /// `.NAME.tmp`, a plot's `STEM.partial-PID.EXT`).
    pub fn claims(&self, name: &str) -> bool {
        (self.files)(name) || self.is_leftover(name)
    }

    fn is_leftover(&self, name: &str) -> bool {
        is_atomic_tmp(name, self.files) || partial_target(name).is_some_and(|n| (self.files)(&n))
    }

    /// Every path under `dir` that `pick` selects among this writer's names, depth first
    /// (files before the directories that hold them); `dirs` gets the sub-directories walked.
    fn collect(
        &self,
        dir: &Path,
        pick: &dyn Fn(&Owned, &str, &Path) -> bool,
        files: &mut Vec<std::path::PathBuf>,
        dirs: &mut Vec<std::path::PathBuf>,
    ) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        let mut entries: Vec<_> = rd.filter_map(|e| e.ok()).collect();
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let Some(name) = e.file_name().to_str().map(str::to_string) else {
                continue;
            };
            let Ok(t) = e.file_type() else { continue };
            if t.is_dir() {
                if let Some(sub) = (self.dirs)(&name) {
                    sub.collect(&e.path(), pick, files, dirs);
                    dirs.push(e.path());
                }
            } else if pick(self, &name, &e.path()) {
                files.push(e.path());
            }
        }
    }

    /// Remove what `pick` selects, refusing before removing anything when a directory that
    /// holds one of the files is read-only (so that nothing is left half-cleared), and remove
    /// each walked sub-directory that is left empty. Returns the files removed.
    fn remove(
        &self,
        dir: &Path,
        pick: &dyn Fn(&Owned, &str, &Path) -> bool,
    ) -> Result<Vec<std::path::PathBuf>, ClearError> {
        let (mut files, mut dirs) = (Vec::new(), Vec::new());
        self.collect(dir, pick, &mut files, &mut dirs);
        for f in &files {
            let parent = f.parent().unwrap_or(dir);
            if std::fs::metadata(parent).is_ok_and(|m| m.permissions().readonly()) {
                return Err(ClearError {
                    path: f.clone(),
                    err: std::io::Error::new(
                        std::io::ErrorKind::PermissionDenied,
                        format!("{} is read-only", parent.display()),
                    ),
                });
            }
        }
        for f in &files {
            match std::fs::remove_file(f) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(err) => {
                    return Err(ClearError {
                        path: f.clone(),
                        err,
                    })
                }
            }
        }
        for d in dirs {
            if std::fs::read_dir(&d).is_ok_and(|mut r| r.next().is_none()) {
                std::fs::remove_dir(&d).map_err(|err| ClearError { path: d, err })?;
            }
        }
        Ok(files)
    }

    /// Remove every file this writer owns in `dir` (its sub-directories included), and nothing
    /// else: the `--force` of its command.
    pub fn clear(&self, dir: &Path) -> Result<Vec<std::path::PathBuf>, ClearError> {
        self.remove(dir, &|o, n, _| o.claims(n))
    }

    /// Remove the leftovers of a killed run in `dir`: the temporaries and partial plots of this
    /// writer's names. Call it only while holding the directory (its lock, or as the one command
    /// writing there). Returns the paths removed.
    pub fn sweep(&self, dir: &Path) -> Result<Vec<std::path::PathBuf>, ClearError> {
        self.remove(dir, &|o, n, _| o.is_leftover(n))
    }

    /// The first of this writer's files already in `dir` (sub-directories included), if any.
    pub fn first_present(&self, dir: &Path) -> Option<std::path::PathBuf> {
        let (mut files, mut dirs) = (Vec::new(), Vec::new());
        self.collect(dir, &|o, n, _| (o.files)(n), &mut files, &mut dirs);
        files.into_iter().next()
    }

    /// Remove the files of this writer in `dir` that this run did not write (`written`, paths
    /// relative to `dir`): a figure an earlier run drew for axes or targets this run does not
    /// have must not stand beside the new results.
    pub fn remove_stale(
        &self,
        dir: &Path,
        written: &[String],
    ) -> Result<Vec<std::path::PathBuf>, ClearError> {
        let written: std::collections::HashSet<std::path::PathBuf> =
            written.iter().map(|w| dir.join(w)).collect();
        self.remove(dir, &|o, n, p| (o.files)(n) && !written.contains(p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_numbered_name_has_its_prefix_enough_digits_and_its_suffix() {
        assert!(is_numbered("chunk-000012.csv", "chunk-", 6, ".csv"));
        assert!(
            !is_numbered("chunk-00012.csv", "chunk-", 6, ".csv"),
            "too few digits"
        );
        assert!(!is_numbered("chunk-00001a.csv", "chunk-", 6, ".csv"));
        assert!(!is_numbered("chunk-000012.tsv", "chunk-", 6, ".csv"));
        assert!(is_numbered("design-2", "design-", 1, ""));
        assert!(
            !is_numbered("design-", "design-", 0, ""),
            "at least one digit"
        );
        assert!(!is_numbered("gen-0003x", "gen-", 4, ""));
    }

    fn is_table(n: &str) -> bool {
        matches!(n, "a.csv" | "report.html")
    }
    fn is_plot(n: &str) -> bool {
        is_figure(n, |s| s.starts_with("fig_"))
    }
    static PLOTS: Owned = Owned {
        files: is_plot,
        dirs: no_dirs,
    };
    static NESTED: Owned = Owned {
        files: is_table,
        dirs: |d| match d {
            "plots" => Some(&PLOTS),
            d if d.starts_with("part-") => Some(&NESTED),
            _ => None,
        },
    };

    #[test]
    fn leftover_names_are_recognised_and_others_are_not() {
        assert!(is_partial_plot("velocity_map.partial-4242.svg"));
        assert!(is_partial_plot("a.b.partial-1.png"));
        assert!(!is_partial_plot("my.partial-notes.svg"));
        assert!(!is_partial_plot(".partial-12.svg"));
        assert!(!is_partial_plot("velocity_map.partial-12.txt"));
        assert!(is_atomic_tmp(".a.csv.tmp", is_table));
        assert!(!is_atomic_tmp(".my.tmp", is_table));
        assert!(PLOTS.claims("fig_1.partial-9.svg") && !PLOTS.claims("mine.partial-9.svg"));
        assert!(NESTED.claims(".report.html.tmp") && !NESTED.claims("notes.txt"));
    }

    fn tree(p: &Path, files: &[&str]) {
        for f in files {
            std::fs::create_dir_all(p.join(f).parent().unwrap()).unwrap();
            std::fs::write(p.join(f), "x").unwrap();
        }
    }

    fn left(p: &Path) -> Vec<String> {
        let mut out = Vec::new();
        fn walk(root: &Path, d: &Path, out: &mut Vec<String>) {
            for e in std::fs::read_dir(d).unwrap() {
                let e = e.unwrap();
                if e.file_type().unwrap().is_dir() {
                    walk(root, &e.path(), out);
                } else {
                    out.push(e.path().strip_prefix(root).unwrap().display().to_string());
                }
            }
        }
        walk(p, p, &mut out);
        out.sort();
        out
    }

    #[test]
    fn clearing_removes_the_writers_files_at_every_depth_and_keeps_a_users() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        tree(
            p,
            &[
                "a.csv",
                "notes.txt",
                ".report.html.tmp",
                "plots/fig_1.svg",
                "plots/fig_2.partial-7.png",
                "plots/mine.svg",
                "part-3/a.csv",
                "part-3/plots/fig_9.png",
                "other/a.csv",
            ],
        );
        let removed = NESTED.clear(p).unwrap();
        assert_eq!(removed.len(), 6, "{removed:?}");
        assert_eq!(left(p), ["notes.txt", "other/a.csv", "plots/mine.svg"]);
        assert!(!p.join("part-3").exists(), "an emptied sub-directory goes");
    }

    #[test]
    fn sweeping_removes_only_leftovers_and_stale_removal_keeps_what_was_written() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        tree(
            p,
            &[
                "a.csv",
                ".a.csv.tmp",
                "plots/fig_1.svg",
                "plots/fig_1.partial-3.svg",
                "plots/fig_2.svg",
            ],
        );
        NESTED.sweep(p).unwrap();
        assert_eq!(left(p), ["a.csv", "plots/fig_1.svg", "plots/fig_2.svg"]);
        NESTED
            .remove_stale(p, &["a.csv".into(), "plots/fig_2.svg".into()])
            .unwrap();
        assert_eq!(left(p), ["a.csv", "plots/fig_2.svg"]);
    }

    #[cfg(unix)]
    #[test]
    fn a_read_only_directory_is_named_and_nothing_is_removed() {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        tree(p, &["a.csv", "plots/fig_1.svg"]);
        std::fs::set_permissions(p.join("plots"), std::fs::Permissions::from_mode(0o555)).unwrap();
        let e = NESTED.clear(p).unwrap_err();
        std::fs::set_permissions(p.join("plots"), std::fs::Permissions::from_mode(0o755)).unwrap();
        assert!(e.to_string().contains("fig_1.svg"), "{e}");
        assert!(e.to_string().contains("read-only"), "{e}");
        assert_eq!(
            left(p),
            ["a.csv", "plots/fig_1.svg"],
            "nothing half-cleared"
        );
    }
}

/// The kinds of output directory vibromap writes, each known by a file only it writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    Study,
    Merge,
    Lookup,
    Scenario,
    Chart,
    /// `vibromap designs --out`: tables only, no file of its own to be known by.
    Designs,
    /// `vibromap plot --out`: figures only.
    Slices,
    Optimize,
}

impl OutputKind {
    pub const ALL: [OutputKind; 8] = [
        OutputKind::Study,
        OutputKind::Merge,
        OutputKind::Lookup,
        OutputKind::Scenario,
        OutputKind::Chart,
        OutputKind::Designs,
        OutputKind::Slices,
        OutputKind::Optimize,
    ];

    pub fn name(self) -> &'static str {
        match self {
            OutputKind::Study => "study",
            OutputKind::Merge => "merge",
            OutputKind::Lookup => "control law",
            OutputKind::Scenario => "scenario",
            OutputKind::Chart => "conveying chart",
            OutputKind::Designs => "designs table",
            OutputKind::Slices => "plot",
            OutputKind::Optimize => "optimisation",
        }
    }

    /// The files whose presence says a directory holds this kind's outputs.
    pub fn markers(self) -> &'static [&'static str] {
        match self {
            OutputKind::Study => &["journal.json", "journal.log"],
            OutputKind::Merge => &["merge.json"],
            OutputKind::Lookup => &["control-law.toml"],
            OutputKind::Scenario => &["summary.json"],
            OutputKind::Chart => &["conveying_chart.csv"],
            OutputKind::Optimize => &["optimize.toml"],
            OutputKind::Designs | OutputKind::Slices => &[],
        }
    }
}

/// Why a directory may not be used for an output, in one message with the fix: the user's to
/// fix (the CLI exits with status 2).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// The one rule of an `--out` for the commands that write beside nothing else of vibromap's: a
/// directory that holds another kind's outputs (its marker file, or a study's results.csv) is
/// refused, since one command's files would replace or stand beside another's (a chart's
/// manifest.json over a study's, a designs table over the one a journal vouches for); the root
/// of the file system is never an output directory. `Err` is the message, with the fix.
pub fn claim(out: &Path, kind: OutputKind) -> Result<(), Refused> {
    let shown = out.display();
    if out.symlink_metadata().is_ok() && !out.exists() {
        let target = std::fs::read_link(out)
            .map(|t| t.display().to_string())
            .unwrap_or_else(|_| "?".into());
        return Err(Refused(format!(
            "`--out`: {shown} is a symbolic link to {target}, which does not exist; create the directory it points to, or give another --out"
        )));
    }
    let resolved = std::fs::canonicalize(out).unwrap_or_else(|_| out.to_path_buf());
    if resolved.parent().is_none() {
        return Err(Refused(format!(
            "`--out`: {shown} is the root of the file system; give the {} a directory of its own",
            kind.name()
        )));
    }
    for other in OutputKind::ALL.into_iter().filter(|&k| k != kind) {
        if let Some(m) = other.markers().iter().find(|m| out.join(m).exists()) {
            return Err(Refused(format!(
                "`--out`: {shown} holds the outputs of a {} ({m}); give the {} a directory of its own, e.g. {}",
                other.name(),
                kind.name(),
                out.join(kind.name().replace(' ', "-")).display()
            )));
        }
    }
    if !matches!(kind, OutputKind::Study | OutputKind::Merge) && out.join("results.csv").exists() {
        return Err(Refused(format!(
            "`--out`: {shown} holds a study's results.csv; give the {} a directory of its own, e.g. {}",
            kind.name(),
            out.join(kind.name().replace(' ', "-")).display()
        )));
    }
    Ok(())
}

/// The names in `paths` (relative to a directory) that lie in its sub-directory `sub`,
/// relative to `sub`.
pub fn under(sub: &str, paths: &[String]) -> Vec<String> {
    paths
        .iter()
        .filter_map(|p| p.strip_prefix(sub)?.strip_prefix('/'))
        .map(str::to_string)
        .collect()
}

/// Make `out` ready for a `kind` writer that owns `owned` there, by the one rule: the directory
/// is empty (or missing: created), or it holds this kind's outputs and `force` replaces exactly
/// those files, or it is refused with the fix. A file of the writer's names without the kind's
/// marker (a user's `series.csv`, a run killed before its marker) is the writer's to replace only
/// under `force` as well. Leftovers of a killed run are swept. `Err` is the message.
pub fn prepare(out: &Path, kind: OutputKind, owned: &Owned, force: bool) -> Result<(), Refused> {
    claim(out, kind)?;
    let shown = out.display();
    if out.exists() && !out.is_dir() {
        return Err(Refused(format!("`--out`: {shown} is not a directory")));
    }
    if force {
        owned.clear(out).map_err(|e| {
            Refused(format!(
                "`--force`: cannot clear {shown}: {e}; make it writable, or choose another --out"
            ))
        })?;
    } else if let Some(m) = kind.markers().iter().find(|m| out.join(m).exists()) {
        return Err(Refused(format!(
            "`--out`: {shown} already holds a {} ({m}); use --force to replace its files, or choose another --out",
            kind.name()
        )));
    } else if let Some(f) = owned.first_present(out) {
        return Err(Refused(format!(
            "`--out`: {} is in the way: the {} would overwrite it, and nothing says vibromap wrote it; use --force to replace it, or choose another --out",
            f.display(),
            kind.name()
        )));
    }
    std::fs::create_dir_all(out)
        .map_err(|e| Refused(format!("`--out`: cannot create {shown}: {e}")))?;
    // Under --force, `clear` took the leftovers with the rest.
    if !force {
        owned.sweep(out).map_err(|e| {
            Refused(format!(
                "`--out`: cannot remove leftover temporary files in {shown}: {e}"
            ))
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod claim_tests {
    use super::*;

    #[test]
    fn an_out_of_another_kind_or_the_root_is_refused_and_an_own_one_accepted() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(claim(d.path(), OutputKind::Chart), Ok(()), "empty");
        std::fs::write(d.path().join("conveying_chart.csv"), "x").unwrap();
        assert_eq!(claim(d.path(), OutputKind::Chart), Ok(()), "its own kind");
        let e = claim(d.path(), OutputKind::Scenario).unwrap_err().0;
        assert!(
            e.contains("holds the outputs of a conveying chart (conveying_chart.csv)"),
            "{e}"
        );
        std::fs::write(d.path().join("journal.json"), "{}").unwrap();
        let e = claim(d.path(), OutputKind::Chart).unwrap_err().0;
        assert!(e.contains("of a study (journal.json)"), "{e}");
        let e = claim(Path::new("/"), OutputKind::Lookup).unwrap_err().0;
        assert!(e.contains("the root of the file system"), "{e}");
        let r = tempfile::tempdir().unwrap();
        std::fs::write(r.path().join("results.csv"), "index\n").unwrap();
        let e = claim(r.path(), OutputKind::Designs).unwrap_err().0;
        assert!(e.contains("holds a study's results.csv"), "{e}");
    }
}
