//! R1 of the third hostile list (issue 37): every value in a generated script is quoted for its
//! shell by one function (`cli::slurm::script_value`/`script_word`), and a value no line-based
//! script can hold is refused before anything is written. Paths with `$()`, backticks, `;`,
//! quotes, spaces, `*`, `%` and non-ASCII go into `vibromap slurm --out`; the scripts pass
//! `bash -n`, and run against a fake `sbatch` and a fake `vibromap` that record their argv, the
//! arguments are the intended ones and nothing else ran. No Slurm needed.

use crate::common::{refused, run, TINY};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

const HOSTILE: [&str; 9] = [
    "with space",
    "$(touch PWNED-dollar)",
    "`touch PWNED-tick`",
    "semi;touch PWNED-semi",
    "q'uote\"d",
    "star*",
    "ünï-cödé",
    "pct%a%j",
    "$HOME-and-${IFS}",
];

/// A script that appends its argv (each argument NUL-terminated, then a newline) to $RECORD and
/// prints `reply`.
fn recorder(path: &Path, reply: &str) {
    std::fs::write(
        path,
        format!(
            "#!/bin/sh\nfor a in \"$@\"; do printf '%s\\0' \"$a\"; done >> \"$RECORD\"\necho >> \"$RECORD\"\necho {reply}\n"
        ),
    )
    .unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn recorded(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| {
            l.split('\0')
                .filter(|a| !a.is_empty())
                .map(str::to_string)
                .collect()
        })
        .collect()
}

fn pwned(root: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("PWNED")
            {
                found.push(p.clone());
            }
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
    found
}

#[test]
fn hostile_paths_reach_sbatch_and_the_jobs_as_the_intended_arguments_and_run_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    std::fs::write(root.join("t.toml"), TINY).unwrap();
    let bin = root.join("bin");
    std::fs::create_dir(&bin).unwrap();
    recorder(&bin.join("sbatch"), "4242");
    recorder(&bin.join("vibromap"), "job");
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    for name in HOSTILE {
        let parent = root.join(name);
        std::fs::create_dir(&parent).unwrap();
        let out = parent.join("cluster");
        let o = run(
            &[
                "slurm",
                "t.toml",
                "--shards",
                "2",
                "--out",
                out.to_str().unwrap(),
                "--vibromap",
                bin.join("vibromap").to_str().unwrap(),
            ],
            root,
        );
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let out = out.canonicalize().unwrap();
        let slurm = out.join("slurm");
        for script in ["array.sbatch", "merge.sbatch", "submit.sh"] {
            let check = Command::new("bash")
                .arg("-n")
                .arg(slurm.join(script))
                .output()
                .unwrap();
            assert!(
                check.status.success(),
                "{name}: {script}: {}",
                String::from_utf8_lossy(&check.stderr)
            );
        }
        let record = root.join(format!(
            "record-{}",
            HOSTILE.iter().position(|h| *h == name).unwrap()
        ));
        let env = |c: &mut Command| {
            c.env("PATH", &path)
                .env("RECORD", &record)
                .current_dir(root);
        };
        let mut submit = Command::new("sh");
        submit.arg(slurm.join("submit.sh"));
        env(&mut submit);
        let o = submit.output().unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            stdout.contains(&format!("results in {}", out.display())),
            "{name}: {stdout}"
        );
        let s = slurm.display().to_string().replace('%', "%%");
        let sbatch = recorded(&record);
        assert_eq!(
            sbatch,
            [
                vec![
                    "--parsable".to_string(),
                    format!("--output={s}/task-%a.log"),
                    slurm.join("array.sbatch").display().to_string(),
                ],
                vec![
                    "--parsable".to_string(),
                    "--dependency=afterok:4242".to_string(),
                    "--kill-on-invalid-dep=yes".to_string(),
                    format!("--output={s}/merge-%j.log"),
                    slurm.join("merge.sbatch").display().to_string(),
                ],
            ],
            "{name}"
        );
        std::fs::remove_file(&record).unwrap();
        // The jobs themselves: task 0 runs shard 1, the merge takes both shards.
        let mut task = Command::new("bash");
        task.arg(slurm.join("array.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", "0");
        env(&mut task);
        assert!(task.status().unwrap().success(), "{name}");
        let mut merge = Command::new("bash");
        merge.arg(slurm.join("merge.sbatch"));
        env(&mut merge);
        assert!(merge.status().unwrap().success(), "{name}");
        let o = out.display().to_string();
        assert_eq!(
            recorded(&record),
            [
                [
                    "study",
                    &format!("{o}/study.toml"),
                    "--out",
                    &format!("{o}/shard-1"),
                    "--shard",
                    "1/2",
                    "--resume",
                    "--quiet"
                ]
                .map(String::from)
                .to_vec(),
                [
                    "merge",
                    &format!("{o}/shard-1"),
                    &format!("{o}/shard-2"),
                    "--out",
                    &o,
                    "--force"
                ]
                .map(String::from)
                .to_vec(),
            ],
            "{name}"
        );
    }
    assert_eq!(pwned(root), Vec::<PathBuf>::new(), "a payload ran");
}

#[test]
fn a_line_break_in_a_script_path_is_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("t.toml"), TINY).unwrap();
    let o = run(
        &[
            "slurm",
            "t.toml",
            "--shards",
            "2",
            "--out",
            "evil\n#SBATCH --wrap=id",
        ],
        tmp.path(),
    );
    refused(&o, &["`--out`", "line break"]);
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["t.toml"], "nothing written");
}
