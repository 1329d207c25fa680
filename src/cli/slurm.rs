//! `vibromap slurm`: write the Slurm batch scripts that run a study as a job array (one task per
//! shard, each resumable) plus a merge job that runs once every shard has succeeded, and a
//! `submit.sh` that submits both; `--submit` runs it. docs/CLUSTER.md explains the layout.

use super::study::{load_study, shell_word};
use super::usage;
use crate::study::EMBEDDED_QUICK_STUDY;
use anyhow::Context;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file (TOML); without one, the embedded quick study.
    pub file: Option<PathBuf>,
    /// Number of shards, i.e. array tasks.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub shards: u64,
    /// Directory on a file system every node sees: scripts, shard outputs and merged results.
    #[arg(long)]
    pub out: PathBuf,
    /// GPUs per array task (`#SBATCH --gpus-per-task`); none requested when left out.
    #[arg(long, value_name = "G")]
    pub gpus_per_task: Option<u32>,
    /// CPU cores per array task (`#SBATCH --cpus-per-task`); the CPU backend uses that many threads.
    #[arg(long, value_name = "C")]
    pub cpus_per_task: Option<u32>,
    /// Slurm partition (`#SBATCH --partition`); the cluster's default when left out.
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per task (`#SBATCH --time`, e.g. 12:00:00). A task cut off by it resumes when
    /// the script is submitted again.
    #[arg(long)]
    pub time: Option<String>,
    /// The vibromap binary the jobs run (default: this one). It must exist at that path on the nodes.
    #[arg(long, value_name = "PATH")]
    pub vibromap: Option<PathBuf>,
    /// Also submit: run the written submit.sh (needs `sbatch`).
    #[arg(long)]
    pub submit: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let study = load_study(a.file.as_deref())?;
    let shards = a.shards as usize;
    if shards > study.len() {
        return Err(usage(format!(
            "`--shards`: the study has {} instances, so at most {} shards make sense, got {shards}",
            study.len(),
            study.len()
        )));
    }
    for (key, v) in [("--partition", &a.partition), ("--time", &a.time)] {
        if v.as_deref().is_some_and(|s| {
            s.is_empty()
                || s.chars()
                    .any(|c| c.is_whitespace() || "'\"$`\\".contains(c))
        }) {
            return Err(usage(format!(
                "`{key}`: `{}` is not a valid Slurm value",
                v.as_deref().unwrap()
            )));
        }
    }
    // Every path that goes into a script is checked before anything is written (R1).
    script_value("--out", &a.out)?;
    if let Some(p) = &a.vibromap {
        script_value("--vibromap", p)?;
    }
    let slurm_dir = a.out.join("slurm");
    std::fs::create_dir_all(&slurm_dir).map_err(|e| {
        usage(format!(
            "`--out`: cannot create {}: {e}",
            slurm_dir.display()
        ))
    })?;
    // Absolute paths: jobs start in whatever directory the node gives them.
    let out = a
        .out
        .canonicalize()
        .with_context(|| format!("resolving {}", a.out.display()))?;
    let exe = match &a.vibromap {
        Some(p) => p
            .canonicalize()
            .map_err(|e| usage(format!("`--vibromap`: {}: {e}", p.display())))?,
        None => std::env::current_exe().context("finding this program's path")?,
    };
    script_value("--vibromap", &exe)?;
    script_value("--out", &out)?;
    // A frozen copy, so that editing the study file later cannot mix two studies' shards.
    let text = match &a.file {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| usage(format!("cannot read study file {}: {e}", p.display())))?,
        None => EMBEDDED_QUICK_STUDY.to_string(),
    };
    let study_copy = out.join("study.toml");
    // Shards already computed there belong to that copy; a new study must not inherit them.
    if std::fs::read_to_string(&study_copy).is_ok_and(|old| old != text) {
        return Err(usage(format!(
            "`--out`: {} was set up for another study ({} differs from the study given); choose another --out, or delete that directory to start over",
            out.display(),
            study_copy.display()
        )));
    }
    std::fs::write(&study_copy, text).map_err(|e| {
        usage(format!(
            "`--out`: cannot write {}: {e}",
            study_copy.display()
        ))
    })?;

    for k in 1.. {
        let dir = out.join(format!("shard-{k}"));
        if !dir.is_dir() {
            break;
        }
        if let Ok(Some(j)) = crate::study::record::journal::Journal::load(&dir) {
            if let Some(s) = j.shard.filter(|s| s.n != shards) {
                return Err(usage(format!(
                    "`--shards`: {} already holds shard {s} of a {}-way split; use --shards {} to go on with it, or another --out",
                    dir.display(),
                    s.n,
                    s.n
                )));
            }
        }
    }

    let q = |p: &Path| script_word(p);
    let job = format!(
        "vibromap-{}",
        study
            .name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            })
            .collect::<String>()
    );
    let mut common = String::new();
    if let Some(p) = &a.partition {
        writeln!(common, "#SBATCH --partition={p}")?;
    }
    if let Some(t) = &a.time {
        writeln!(common, "#SBATCH --time={t}")?;
    }

    let mut array = String::new();
    writeln!(array, "#!/bin/bash")?;
    writeln!(array, "# Written by `vibromap slurm`: shard K of {shards} of study `{}` per array task (K = task id + 1).", study.name)?;
    writeln!(array, "# Each task resumes its shard's journal, so a requeued or resubmitted task loses at most one chunk.")?;
    writeln!(array, "#SBATCH --job-name={job}")?;
    writeln!(array, "#SBATCH --array=0-{}", shards - 1)?;
    writeln!(array, "#SBATCH --ntasks=1")?;
    if let Some(c) = a.cpus_per_task {
        writeln!(array, "#SBATCH --cpus-per-task={c}")?;
    }
    if let Some(g) = a.gpus_per_task {
        writeln!(array, "#SBATCH --gpus-per-task={g}")?;
    }
    writeln!(array, "#SBATCH --requeue")?;
    writeln!(array, "#SBATCH --open-mode=append")?;
    // The logs' paths are given on submit.sh's sbatch command line, where the shell quotes
    // them: an #SBATCH line has no quoting a path with spaces or quotes survives.
    writeln!(
        array,
        "# Logs: slurm/task-<task>.log beside this file when submitted by submit.sh."
    )?;
    array.push_str(&common);
    writeln!(array, "set -euo pipefail")?;
    writeln!(array, "K=$((SLURM_ARRAY_TASK_ID + 1))")?;
    writeln!(array, "if [ -n \"${{SLURM_CPUS_PER_TASK:-}}\" ]; then export RAYON_NUM_THREADS=$SLURM_CPUS_PER_TASK; fi")?;
    writeln!(
        array,
        "exec {} study {} --out {}/shard-$K --shard $K/{shards} --resume --quiet",
        q(&exe),
        q(&study_copy),
        q(&out)
    )?;

    let mut merge = String::new();
    writeln!(merge, "#!/bin/bash")?;
    writeln!(
        merge,
        "# Written by `vibromap slurm`: merges the {shards} shards of study `{}` into {}.",
        study.name,
        out.display()
    )?;
    writeln!(merge, "#SBATCH --job-name={job}-merge")?;
    writeln!(merge, "#SBATCH --ntasks=1")?;
    writeln!(
        merge,
        "# Log: slurm/merge-<job>.log beside this file when submitted by submit.sh."
    )?;
    merge.push_str(&common);
    writeln!(merge, "set -euo pipefail")?;
    let dirs: Vec<String> = (1..=shards)
        .map(|k| q(&out.join(format!("shard-{k}"))))
        .collect();
    // The merge job owns the merged outputs in `--out`: --force lets a resubmitted merge replace
    // those of a merge that was cut off (a timeout), and touches no other file there.
    writeln!(
        merge,
        "exec {} merge {} --out {} --force",
        q(&exe),
        dirs.join(" "),
        q(&out)
    )?;

    let mut submit = String::new();
    writeln!(submit, "#!/bin/sh")?;
    writeln!(submit, "# Submit the shards as one job array, then the merge, which starts only once every shard succeeded.")?;
    writeln!(submit, "set -eu")?;
    writeln!(submit, "here=$(cd \"$(dirname \"$0\")\" && pwd)")?;
    let log = |name: &str| {
        shell_word(&format!(
            "--output={}/{name}",
            slurm_pattern(&slurm_dir_abs(&out))
        ))
    };
    writeln!(
        submit,
        "array=$(sbatch --parsable {} \"$here/array.sbatch\")",
        log("task-%a.log")
    )?;
    writeln!(submit, "array=${{array%%;*}}")?;
    writeln!(submit, "merge=$(sbatch --parsable --dependency=afterok:$array --kill-on-invalid-dep=yes {} \"$here/merge.sbatch\")", log("merge-%j.log"))?;
    writeln!(submit, "merge=${{merge%%;*}}")?;
    writeln!(
        submit,
        "echo \"array job $array ({shards} shards), merge job $merge; results in \"{}",
        q(&out)
    )?;

    let files = [
        ("array.sbatch", array),
        ("merge.sbatch", merge),
        ("submit.sh", submit),
    ];
    for (name, body) in &files {
        let p = slurm_dir.join(name);
        std::fs::write(&p, body)
            .map_err(|e| usage(format!("`--out`: cannot write {}: {e}", p.display())))?;
        make_executable(&p)?;
    }
    for (name, _) in &files {
        println!("{}", out.join("slurm").join(name).display());
    }
    let submit_path = out.join("slurm/submit.sh");
    if !a.submit {
        eprintln!("submit with: sh {}", q(&submit_path));
        return Ok(());
    }
    let status = std::process::Command::new("sh").arg(&submit_path).status();
    match status {
        Ok(s) if s.success() => Ok(()),
        Ok(s) => anyhow::bail!(
            "{} failed ({s}); is `sbatch` on PATH and the cluster up?",
            submit_path.display()
        ),
        Err(e) => anyhow::bail!("cannot run {}: {e}", submit_path.display()),
    }
}

/// R1, the one rule for a value in a generated script: a path that no line-based script can
/// hold (a newline or carriage return, or not UTF-8) is refused naming its flag; every path
/// checked here is then written by [`script_word`] as one shell word ([`shell_word`]: single
/// quotes, so `$()`, backticks, `;`, `*` and spaces are inert).
fn script_value(flag: &str, p: &Path) -> anyhow::Result<()> {
    let s = p.to_str().ok_or_else(|| {
        usage(format!(
            "`{flag}`: {} is not valid UTF-8, which a generated script cannot name; use a path in UTF-8",
            p.display()
        ))
    })?;
    if s.contains(['\n', '\r']) {
        return Err(usage(format!(
            "`{flag}`: {s:?} holds a line break, which a generated script cannot hold; use a path without one"
        )));
    }
    Ok(())
}

/// A path checked by [`script_value`] (always, before this is called) as one shell word.
fn script_word(p: &Path) -> String {
    shell_word(&p.display().to_string())
}

/// A directory as the fixed part of a Slurm filename pattern: `%` doubled, so that only the
/// pattern's own `%a`/`%j` are replaced.
fn slurm_pattern(dir: &str) -> String {
    dir.replace('%', "%%")
}

fn slurm_dir_abs(out: &Path) -> String {
    out.join("slurm").display().to_string()
}

fn make_executable(p: &Path) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let mut perm = std::fs::metadata(p)?.permissions();
    perm.set_mode(0o755);
    std::fs::set_permissions(p, perm)?;
    Ok(())
}
