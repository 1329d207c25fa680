//! The batch study engine end to end on the CPU backend, study-file validation, and the fallback
//! when no GPU adapter can be found.

use std::path::Path;

use crate::common;
use common::{ok, vibromap};
use vibromap::study::Study;

/// `common::TINY` with 0.05 s windows and the feed mass as a `{ from, to, steps }` range, so
/// that the range form is read on every run of these tests.
const RANGED: &str = r#"
name = "tiny"
replicas = 2
dt = 1e-5
t_settle = 0.05
t_average = 0.05
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 138.0]
feed_mass = { from = 10.0, to = 30.0, steps = 3 }
"#;

fn study_err(text: &str) -> String {
    Study::from_toml_str(text, "t")
        .expect_err(&format!("accepted:\n{text}"))
        .to_string()
}

#[test]
fn study_files_are_validated_with_the_key_named() {
    // An empty axis does not make the grid's size zero: the axis of 2 × 10⁷ values beside it is
    // refused before it is built (the fuzzer found 4.3e9 steps beside `eccentricity = []`).
    assert!(study_err(
        "[axes]\nomega = { from = 1.0, to = 1.0, steps = 20000000 }\neccentricity = []\n"
    )
    .contains("beyond the limit"));
    assert!(study_err("[axes]\nomega = []\n").contains("axes.omega"));
    assert!(
        study_err("[axes]\nomega = { from = 130.0, to = 140.0, steps = 0 }\n")
            .contains("axes.omega.steps")
    );
    assert!(study_err("[axes]\nfeed_mass = [10.0, -5.0]\n").contains("axes.feed_mass"));
    assert!(study_err("[axes]\nomega = \"fast\"\n").contains("list of numbers"));
    assert!(study_err("replicas = 0\n").contains("replicas"));
    assert!(study_err("backend = \"tpu\"\n").contains("backend"));
    assert!(study_err("omegas = [1.0]\n").contains("omegas"));
    assert!(study_err("[params.feed]\nrestitution = 2.0\n").contains("params.feed.restitution"));
    assert!(study_err("settle_window = -0.5\n").contains("`settle_window`"));
    let e = study_err("dt = 1e-3\n");
    assert!(e.contains("`dt`") && e.contains("stability limit"), "{e}");
    let e = study_err("replicas = 2\n[axes\n");
    assert!(e.contains("line 2"), "{e}");
}

#[test]
fn the_grid_is_the_product_of_the_axes_and_replicas() {
    let s = Study::from_toml_str(RANGED, "t").unwrap();
    let inst = s.instances();
    assert_eq!(inst.len(), 2 * 3 * 2);
    assert_eq!(
        inst.iter().map(|i| i.index).collect::<Vec<_>>(),
        (0..12).collect::<Vec<_>>()
    );
    assert_eq!(s.feed_mass, vec![10.0, 20.0, 30.0]);
    assert!(
        inst.iter().all(|i| i.eccentricity == 0.086),
        "a left-out axis takes the default"
    );
}

#[test]
fn a_cpu_study_writes_one_row_per_instance_a_manifest_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), RANGED).unwrap();
    let out = vibromap(
        &["study", "tiny.toml", "--out", "res", "--quiet"],
        dir.path(),
        &[],
    );
    ok(&out);
    let res = dir.path().join("res");
    let mut rdr = csv::Reader::from_path(res.join("results.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header,
        vibromap::output::results::RESULT_COLUMNS
            .map(String::from)
            .to_vec()
    );
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 12);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0].parse::<usize>().unwrap(), i);
        assert!(["ok", "unsettled"].contains(&&r[6]), "status {}", &r[6]);
        assert!(r[7].parse::<f64>().unwrap().is_finite());
    }
    let points = std::fs::read_to_string(res.join("points.csv")).unwrap();
    assert_eq!(points.lines().count(), 1 + 6);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["engine"]["backend"], "cpu");
    assert_eq!(m["instances"], 12);
    assert!(m["instance_steps_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(m["study"]["replicas"], 2);
    for f in [
        "plots/velocity_vs_omega.png",
        "plots/velocity_vs_omega.svg",
        "plots/velocity_map.png",
        "plots/velocity_map.svg",
    ] {
        assert!(
            std::fs::metadata(res.join(f))
                .map(|m| m.len() > 1000)
                .unwrap_or(false),
            "missing plot {f}"
        );
    }
    // Exactly these files, recursively: no atomic-write temporary, no plot partial, nothing
    // else left behind (`results.partial.csv`, checked here before, is a name nothing writes).
    let mut files = Vec::new();
    let mut todo = vec![res.clone()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else {
                files.push(p.strip_prefix(&res).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    files.sort();
    // The chunk count follows the thread count (8 instances per thread): chunk-000000.csv first.
    let (chunks, files): (Vec<_>, Vec<_>) =
        files.into_iter().partition(|f| f.starts_with("chunks/"));
    assert_eq!(chunks[0], "chunks/chunk-000000.csv");
    assert!(
        chunks
            .iter()
            .all(|c| c.len() == "chunks/chunk-000000.csv".len()
                && c.starts_with("chunks/chunk-")
                && c.ends_with(".csv")),
        "{chunks:?}"
    );
    assert_eq!(
        files,
        [
            ".vibromap.lock",
            "journal.json",
            "journal.log",
            "manifest.json",
            "plots/velocity_map.png",
            "plots/velocity_map.svg",
            "plots/velocity_vs_omega.png",
            "plots/velocity_vs_omega.svg",
            "points.csv",
            "report.html",
            "results.csv",
            "study.toml",
        ]
    );
}

#[test]
fn a_diverging_instance_is_flagged_and_the_batch_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    // 20 m of eccentricity shakes the machine far beyond the 1 m runaway bound.
    let text = RANGED.replace(
        "feed_mass = { from = 10.0, to = 30.0, steps = 3 }",
        "feed_mass = [20.0]\neccentricity = [0.086, 20.0]",
    );
    std::fs::write(dir.path().join("div.toml"), text).unwrap();
    let out = vibromap(
        &["study", "div.toml", "--out", "res", "--quiet"],
        dir.path(),
        &[],
    );
    ok(&out);
    let rows =
        vibromap::output::results::read_results(&dir.path().join("res/results.csv")).unwrap();
    assert_eq!(rows.len(), 8);
    for r in &rows {
        if r.eccentricity == 20.0 {
            assert_eq!(r.status, "diverged");
            assert!(r.velocity_mean.is_nan());
        } else {
            assert_ne!(r.status, "diverged");
            assert!(r.velocity_mean.is_finite());
        }
    }
}

#[test]
fn the_gpu_precision_flag_on_the_cpu_is_refused_with_a_pointer_to_the_cpu_s_own() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.toml"), RANGED).unwrap();
    let o = vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "x",
            "--backend",
            "cpu",
            "--precision",
            "f32",
            "--quiet",
        ],
        dir.path(),
        &[],
    );
    common::refused_in_one_line(
        &o,
        &["--precision f32", "GPU kernel's", "--cpu-precision f32"],
    );
    assert!(!dir.path().join("x").exists(), "nothing written");
}

#[test]
fn a_study_on_the_cpu_s_f32_lanes_is_recorded_as_f32_and_agrees_with_the_f64_reference() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.toml"), RANGED).unwrap();
    let run = |out: &str, extra: &[&str]| {
        let mut args = vec!["study", "t.toml", "--out", out, "--quiet"];
        args.extend_from_slice(extra);
        ok(&vibromap(&args, dir.path(), &[]));
        let m: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(out).join("manifest.json")).unwrap(),
        )
        .unwrap();
        let rows =
            vibromap::output::results::read_results(&dir.path().join(out).join("results.csv"))
                .unwrap();
        (m, rows)
    };
    let (m64, r64) = run("f64", &[]);
    let (m32, r32) = run("f32", &["--cpu-precision", "f32"]);
    assert_eq!(m64["engine"]["precision"], "f64", "{}", m64["engine"]);
    assert_eq!(m32["engine"]["precision"], "f32", "{}", m32["engine"]);
    assert_eq!(m32["engine"]["backend"], "cpu");
    assert_eq!(m32["study"]["cpu_precision"], "f32");
    // A record without the key is an f64 one (records written before it existed).
    assert!(
        m64["study"].get("cpu_precision").is_none(),
        "{}",
        m64["study"]
    );
    // The session's engine in the journal (the study's own `precision` is the GPU's, f32 here).
    let journal: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("f32/journal.json")).unwrap(),
    )
    .unwrap();
    let engines: Vec<_> = journal["sessions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["engine"]["backend"].clone(),
                s["engine"]["precision"].clone(),
            )
        })
        .collect();
    assert_eq!(engines, [("cpu".into(), "f32".into())], "{journal}");
    assert_eq!(r64.len(), r32.len());
    let mut differ = 0;
    for (a, b) in r64.iter().zip(&r32) {
        assert_eq!((a.omega_ss, a.feed_mass), (b.omega_ss, b.feed_mass));
        assert_eq!(a.status, b.status);
        let dv = (a.velocity_mean - b.velocity_mean).abs();
        assert!(
            dv <= 1e-3,
            "ω {} m {}: f64 {} against f32 {}",
            a.omega_ss,
            a.feed_mass,
            a.velocity_mean,
            b.velocity_mean
        );
        differ += (a.velocity_mean != b.velocity_mean) as usize;
    }
    assert!(
        differ > 0,
        "the f32 run returned the f64 results: it did not run in f32"
    );
    // The f32 lanes integrate the implicit scheme only.
    std::fs::write(
        dir.path().join("e.toml"),
        RANGED.replace(
            "backend = \"cpu\"",
            "backend = \"cpu\"\nscheme = \"explicit\"",
        ),
    )
    .unwrap();
    let o = vibromap(
        &[
            "study",
            "e.toml",
            "--out",
            "e",
            "--cpu-precision",
            "f32",
            "--quiet",
        ],
        dir.path(),
        &[],
    );
    common::refused_in_one_line(&o, &["cpu_precision", "implicit scheme only"]);
    assert!(!dir.path().join("e").exists(), "nothing written");
}

#[test]
fn without_an_adapter_auto_falls_back_to_the_cpu_and_gpu_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("tiny.toml"),
        RANGED.replace("backend = \"cpu\"", "backend = \"auto\""),
    )
    .unwrap();
    // An empty Vulkan driver list: the loader finds no device at all.
    let no_gpu = [
        ("VK_ICD_FILENAMES", "/nonexistent.json"),
        ("VK_DRIVER_FILES", "/nonexistent.json"),
    ];
    let out = vibromap(
        &["study", "tiny.toml", "--out", "res", "--quiet"],
        dir.path(),
        &no_gpu,
    );
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("warning:").count(),
        1,
        "exactly one warning line: {stderr}"
    );
    assert!(stderr.contains("running on the CPU"), "{stderr}");
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("res/manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(m["engine"]["backend"], "cpu");
    assert!(m["engine"]["fallback_reason"].is_string());

    let out = vibromap(
        &[
            "study",
            "tiny.toml",
            "--out",
            "res2",
            "--quiet",
            "--backend",
            "gpu",
        ],
        dir.path(),
        &no_gpu,
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("backend = \"gpu\"") && stderr.contains("no GPU"),
        "{stderr}"
    );
}

#[test]
fn an_output_directory_that_cannot_be_created_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), RANGED).unwrap();
    std::fs::write(dir.path().join("file"), "not a directory").unwrap();
    let out = vibromap(
        &["study", "tiny.toml", "--out", "file/res", "--quiet"],
        dir.path(),
        &[],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
}

#[test]
fn every_shipped_study_file_is_valid_and_keeps_the_default_step() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let study = Study::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!study.is_empty(), "{}: empty grid", path.display());
        let law = study.params.feed.contact;
        assert_eq!(
            study.timing.dt,
            vibromap::engine::cpu::default_dt(law, study.timing.scheme),
            "{}: shipped maps use the validated step",
            path.display()
        );
        n += 1;
    }
    assert!(
        n >= 5,
        "quick, paper-fig5, paper-fig9, eccentricity, fig9-chaotic-end: found {n}"
    );
}

#[test]
fn a_dry_run_sizes_the_study_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), RANGED).unwrap();
    let out = vibromap(
        &["study", "tiny.toml", "--out", "never", "--dry-run"],
        dir.path(),
        &[],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    ok(&out);
    assert!(stdout.contains("12 instances × 10000 steps"), "{stdout}");
    assert!(stdout.contains("estimated wall time"), "{stdout}");
    assert!(
        !dir.path().join("never").exists(),
        "a dry run must not create --out"
    );
    let shard = vibromap(
        &[
            "study",
            "tiny.toml",
            "--out",
            "never",
            "--dry-run",
            "--shard",
            "2/4",
        ],
        dir.path(),
        &[],
    );
    assert!(
        String::from_utf8_lossy(&shard.stdout).contains("3 instances"),
        "{}",
        String::from_utf8_lossy(&shard.stdout)
    );
}

/// The manifest counts the steps the runs took: with steady-state detection a point stops
/// settling early, and `instance_steps` is its detected settling plus the averaging window, not
/// the cap.
#[test]
fn the_manifest_counts_the_steps_the_runs_took() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("smooth.toml"),
        "name = \"smooth\"\nreplicas = 1\nbackend = \"cpu\"\nt_settle = 2.0\nt_average = 0.05\n\
         settle_window = 0.05\n\n[axes]\nomega = [150.0]\nfeed_mass = [0.0]\n",
    )
    .unwrap();
    let out = vibromap(
        &["study", "smooth.toml", "--out", "res", "--quiet"],
        dir.path(),
        &[],
    );
    ok(&out);
    let res = dir.path().join("res");
    let mut rdr = csv::Reader::from_path(res.join("results.csv")).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = headers.iter().position(|h| h == "settle_time").unwrap();
    let row = rdr.records().next().unwrap().unwrap();
    let settle: f64 = row[col].parse().unwrap();
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("manifest.json")).unwrap()).unwrap();
    let study = Study::from_file(&dir.path().join("smooth.toml")).unwrap();
    let dt = study.timing.dt;
    assert!(settle < 1.0, "precondition: detected early ({settle} s)");
    let expected = (settle / dt).round() as u64 + study.timing.average_steps();
    assert_eq!(m["instance_steps"].as_u64().unwrap(), expected);
    assert!(expected < study.timing.total_steps());
}

/// Edit the JSON file `path` in place.
fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn a_study_read_back_from_the_journal_or_the_manifest_is_validated_as_a_study_file() {
    use vibromap::study::record::manifest::Manifest;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("tiny.toml"), RANGED).unwrap();
    let out = vibromap(&["study", "tiny.toml", "--out", "res", "--quiet"], d, &[]);
    ok(&out);
    let res = d.join("res");
    assert!(Manifest::load(&res).unwrap().is_some());
    assert!(Manifest::load_study(&res).unwrap().is_some());
    // A step beyond the stability limit, which the study file would refuse: merge used to take
    // it as it was (nothing recomputes the rows) and write a manifest claiming it.
    edit_json(&res.join("journal.json"), |j| {
        j["study"]["timing"]["dt"] = 1e-3.into()
    });
    let out = vibromap(&["merge", "res", "--out", "m"], d, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    for must in [
        "res/journal.json",
        "`dt`",
        "stability limit",
        "edited or damaged",
    ] {
        assert!(stderr.contains(must), "expected `{must}` in: {stderr}");
    }
    assert!(!d.join("m/results.csv").exists());
    // The manifest, read by `compare` (Manifest::load) and `lookup` (Manifest::load_study).
    edit_json(&res.join("manifest.json"), |m| {
        m["study"]["params"]["feed"]["restitution"] = 2.0.into()
    });
    for e in [
        Manifest::load(&res).map(|_| ()).unwrap_err(),
        Manifest::load_study(&res).map(|_| ()).unwrap_err(),
    ] {
        assert!(
            e.0.contains("manifest.json") && e.0.contains("params.feed.restitution"),
            "{e}"
        );
    }
}
