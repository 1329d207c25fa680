//! `vibromap optimize` (issue 23): a small CMA-ES search through the CLI — its outputs, its
//! refusals, and a SIGKILL mid-run resumed to the same history and best design as an
//! uninterrupted run with the same seed.

use crate::common::{command, ok, refused_in_one_line, run, wait_for};
use std::process::Stdio;

const FILE: &str = r#"
name = "tiny-opt"
[variables]
"eliminators.k_f2" = { from = 2.9e5, to = 3.5e5 }
[operating]
replicas = 1
dt = 1e-5
t_settle = 0.02
t_average = 0.02
contact = "spring-dashpot"
backend = "cpu"
# The short runs move the feed slowly: a band is where |v| exceeds 2 mm/s.
band_threshold = 0.002
[operating.params.feed]
columns = 2
layers = 2
[operating.axes]
omega = { from = 130.0, to = 140.0, steps = 5 }
feed_mass = [10.0]
[objective]
maximize = "left_peak_velocity_min"
[constraints]
amp_max = { max = 0.05 }
# Runs this short do not settle; a real optimisation keeps the default (max = 0).
unsettled_share = { max = 1.0 }
[algorithm]
population = 4
generations = 3
seed = 7
"#;

fn read(p: &std::path::Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn an_optimisation_writes_its_history_and_best_design_and_resumes_a_kill_to_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("o.toml"), FILE).unwrap();
    ok(&run(&["optimize", "o.toml", "--out", "a", "--quiet"], d));
    let history = read(&d.join("a/history.csv"));
    let lines: Vec<&str> = history.lines().collect();
    assert_eq!(
        lines.len(),
        1 + 3 * 4,
        "a header and 3 generations × 4 candidates"
    );
    assert!(lines[0].starts_with("generation,candidate,eliminators.k_f2,feasible,objective"));
    // Every candidate within the bounds; each generation its own study directory.
    for l in &lines[1..] {
        let k: f64 = l.split(',').nth(2).unwrap().parse().unwrap();
        assert!((2.9e5..=3.5e5).contains(&k), "{l}");
    }
    for g in 0..3 {
        assert!(d.join(format!("a/gen-{g:04}/journal.json")).is_file());
    }
    // best.toml is a parameter file the other commands take, holding the best row's value.
    let best = read(&d.join("a/best.toml"));
    let o = run(&["params", "--config", "a/best.toml"], d);
    ok(&o);
    let best_row = lines[1..]
        .iter()
        .filter(|l| l.split(',').nth(3) == Some("true"))
        .max_by(|x, y| {
            let f = |l: &str| l.split(',').nth(4).unwrap().parse::<f64>().unwrap();
            f(x).total_cmp(&f(y))
        })
        .expect("a feasible design");
    let k_best = best_row.split(',').nth(2).unwrap();
    assert!(
        best.contains(&format!("k_f2 = {k_best}")),
        "{k_best} not in\n{best}"
    );
    assert!(d.join("a/best/results.csv").is_file());

    // Refusals: run again without --resume is "nothing to do"; another file into it is refused.
    let again = run(&["optimize", "o.toml", "--out", "a", "--quiet"], d);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to do"));
    std::fs::write(d.join("o2.toml"), FILE.replace("seed = 7", "seed = 8")).unwrap();
    refused_in_one_line(
        &run(&["optimize", "o2.toml", "--out", "a", "--quiet"], d),
        &["holds another optimisation", "--force"],
    );

    // A SIGKILL inside the second generation, then --resume: the same history and best design.
    let child = command(
        &["optimize", "o.toml", "--out", "b", "--quiet"],
        d,
        &[("VIBROMAP_TEST_WRITE_DELAY_MS", "100")],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let mut child = child;
    wait_for("generation 1 started", || {
        d.join("b/gen-0001/journal.json").exists()
    });
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!d.join("b/best.toml").exists(), "killed before the end");
    refused_in_one_line(
        &run(&["optimize", "o.toml", "--out", "b", "--quiet"], d),
        &["holds this optimisation, unfinished", "--resume"],
    );
    ok(&run(
        &["optimize", "o.toml", "--out", "b", "--quiet", "--resume"],
        d,
    ));
    assert_eq!(read(&d.join("b/history.csv")), history);
    assert_eq!(read(&d.join("b/best.toml")), best);
    // The report: convergence, the best against the starting machine, the same after a resume.
    let page = read(&d.join("a/report.html"));
    for part in [
        "id=\"convergence\"",
        "The best design against the starting machine",
        "margin (best)",
        "left_peak_velocity_min",
        "start/report.html",
    ] {
        assert!(page.contains(part), "{part} not in report.html");
    }
    assert!(d.join("a/start/results.csv").is_file());
    assert_eq!(read(&d.join("b/report.html")), page);
}

/// Candidates clamped onto the same face of the box are one design: a generation with two of
/// them runs it once (a study's points must differ; this generation used to be refused) and
/// judges both alike. With σ₀ = 1 and seed 7, generation 1 draws k_f2 = 290 000 twice.
#[test]
fn candidates_clamped_onto_one_bound_are_run_once_and_judged_alike() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let text = FILE.replace("generations = 3", "generations = 3\nsigma0 = 1.0");
    std::fs::write(d.join("a.toml"), text).unwrap();
    ok(&run(&["optimize", "a.toml", "--out", "o", "--quiet"], d));
    let history = read(&d.join("o/history.csv"));
    let gen1: Vec<&str> = history.lines().filter(|l| l.starts_with("1,")).collect();
    let twins: Vec<&str> = gen1
        .iter()
        .filter(|l| l.split(',').nth(2) == Some("290000"))
        .copied()
        .collect();
    assert_eq!(twins.len(), 2, "the case this test is about: {gen1:?}");
    let rest = |l: &str| l.splitn(3, ',').nth(2).unwrap().to_string();
    assert_eq!(rest(twins[0]), rest(twins[1]), "judged alike");
    let points = read(&d.join("o/gen-0001/points.csv"));
    assert_eq!(
        points.lines().count() - 1,
        3 * 5,
        "3 distinct designs × 5 ω"
    );
}

#[test]
fn bad_optimisation_files_are_refused_with_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (from, to, must) in [
        ("left_peak_velocity_min", "peak", "unknown metric `peak`"),
        (
            "from = 2.9e5, to = 3.5e5",
            "from = 3.5e5, to = 2.9e5",
            "`variables.eliminators.k_f2`",
        ),
        (
            "\"eliminators.k_f2\"",
            "\"eliminators.k_ff2\"",
            "variables.eliminators.k_ff2",
        ),
        (
            "generations = 3",
            "generations = 0",
            "`algorithm.generations`",
        ),
        ("omega = {", "# omega = {", "`operating.axes.omega`"),
        (
            "maximize = \"left_peak_velocity_min\"",
            "minimize = \"reversal_distance_max\"",
            "`objective.reversal_target`",
        ),
        (
            "maximize = \"left_peak_velocity_min\"",
            "minimize = \"reversal_distance_max\"\nreversal_target = nan",
            "`objective.reversal_target`: must be a finite frequency > 0 rad/s, got NaN",
        ),
        (
            "maximize = \"left_peak_velocity_min\"",
            "minimize = \"reversal_distance_max\"\nreversal_target = inf",
            "`objective.reversal_target`: must be a finite frequency > 0 rad/s, got inf",
        ),
        (
            "[operating.axes]",
            "[operating.axes]\n\"eliminators.m2\" = [12.0, 14.0]",
            "put the parameters to search under [variables]",
        ),
        (
            "amp_max = { max = 0.05 }",
            "amp_max = { min = 0.05, max = 0.01 }",
            "`constraints.amp_max`: `min` 0.05 is above `max` 0.01",
        ),
        (
            "seed = 7\n",
            "seed = 7\n[bracket]\nrounds = 0\ntolerance = 0.02\n",
            "`bracket.rounds`: must lie in 1..=20",
        ),
        (
            "seed = 7\n",
            "seed = 7\n[bracket]\nrounds = 2\ntolerance = -1\n",
            "`bracket.tolerance`: must be a width in ω > 0 rad/s",
        ),
    ] {
        std::fs::write(d.join("bad.toml"), FILE.replace(from, to)).unwrap();
        refused_in_one_line(
            &run(&["optimize", "bad.toml", "--out", "x", "--quiet"], d),
            &["bad.toml: ", must],
        );
        assert!(!d.join("x").exists(), "nothing written for {must}");
    }
}

#[test]
fn the_shipped_optimisation_files_are_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/optimize");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let text = read(&p);
        let o = vibromap::optimize::Optimize::from_toml_str(&text, "shipped")
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(o.population() >= 4 && !o.variables.is_empty());
        n += 1;
    }
    assert!(n >= 1);
}

/// The shipped example (a) with the microscopic protocol of the test below, as `from` reads.
fn micro_reversal(from: &str) -> String {
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("studies/optimize")
        .join(from);
    let text = read(&shipped).replace(
        "[operating]\nreplicas = 1\n",
        "[operating]\nreplicas = 1\ndt = 1e-5\nt_settle = 0.05\nt_average = 0.05\n\
         contact = \"spring-dashpot\"\nbackend = \"cpu\"\nband_threshold = 0.002\n\
         [operating.params.feed]\ncolumns = 2\nlayers = 2\n",
    );
    let text = text.replace("seed = 1", "seed = 3").replace(
        "reversal_target = 137.0\n",
        "reversal_target = 137.0\n[constraints]\nunsettled_share = { max = 1.0 }\n",
    );
    assert!(text.contains("t_settle = 0.05") && text.contains("generations = 10"));
    text
}

/// Issue 23 item 3 at CI size: example (a) with each design judged on a 1 rad/s grid and its
/// reversal and band edges refined by bracketing rounds (`[bracket]`). The search reaches the
/// target as the fine sweep of its best design confirms, with at most 60 % of the evaluations
/// of the 0.25 rad/s grid of the test below (60 designs × 49 ω), every gap it refined closed or
/// narrowed; and the rounds are durable: with the last generation's rounds and the finished
/// mark removed, `--resume` runs them again and writes the same history byte for byte.
#[test]
fn bracketing_in_omega_finds_the_reversal_with_fewer_evaluations_and_resumes_its_rounds() {
    let text = micro_reversal("reversal-k_f2-bracket.toml");
    assert!(text.contains("steps = 13") && text.contains("[bracket]"));
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("a.toml"), &text).unwrap();
    ok(&run(&["optimize", "a.toml", "--out", "o", "--quiet"], d));
    let o = d.join("o");
    let history = read(&o.join("history.csv"));
    let header: Vec<&str> = history.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = history
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 60);
    let evaluations: usize = rows
        .iter()
        .map(|r| r[col("points")].parse::<usize>().unwrap())
        .sum();
    assert!(
        evaluations > 60 * 13 && evaluations * 10 <= 60 * 49 * 6,
        "{evaluations} evaluations against 2940 on the fine grid"
    );
    assert!(o.join("bracket-0000/round-01.csv").is_file());
    let designs = read(&o.join("best/designs_by_mass.csv"));
    let h: Vec<&str> = designs.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = designs.lines().nth(1).unwrap().split(',').collect();
    let reversal: f64 = row[h.iter().position(|c| *c == "reversal_omega").unwrap()]
        .parse()
        .unwrap();
    assert!(
        (reversal - 137.0).abs() < 0.05,
        "the best design reverses at {reversal} rad/s on the fine sweep"
    );
    // The rounds are durable: the last generation's removed, the finish undone, resumed.
    std::fs::remove_dir_all(o.join("bracket-0009")).unwrap();
    std::fs::remove_file(o.join("best.toml")).unwrap();
    ok(&run(
        &["optimize", "a.toml", "--out", "o", "--quiet", "--resume"],
        d,
    ));
    assert!(o.join("bracket-0009/round-01.csv").is_file());
    assert_eq!(
        read(&o.join("history.csv")),
        history,
        "resumed rounds judged alike"
    );
}

/// Example (a) of issue 23 at CI size (the microscopic protocol, 6 designs × 10 generations, a
/// few seconds): k_f2 alone moves the reversal onto 137 rad/s (the default machine reverses near 136), and the best design's own map at
/// 0.1 rad/s (`best/`, the fine sweep) puts its reversal within 0.05 rad/s of the target. The
/// search sees the reversal on a 0.25 rad/s grid only, so the fine sweep is an independent check
/// (137 rad/s is a node of that grid, where its interpolation is exact: off a node the two differ
/// by up to 0.04 rad/s, seen with 6 generations).
#[test]
fn k_f2_alone_places_the_reversal_on_the_target_as_a_fine_sweep_confirms() {
    let text = micro_reversal("reversal-k_f2.toml");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("a.toml"), &text).unwrap();
    ok(&run(&["optimize", "a.toml", "--out", "o", "--quiet"], d));
    let designs = read(&d.join("o/best/designs_by_mass.csv"));
    let header: Vec<&str> = designs.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "reversal_omega").unwrap();
    let points = header.iter().position(|h| *h == "points").unwrap();
    let row: Vec<&str> = designs.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(row[points], "121", "the fine sweep is 0.1 rad/s");
    let reversal: f64 = row[col].parse().unwrap();
    assert!(
        (reversal - 137.0).abs() < 0.05,
        "the best design reverses at {reversal} rad/s"
    );
    // And the default machine does not: the search had something to do.
    let k: f64 = read(&d.join("o/best.toml"))
        .lines()
        .find_map(|l| l.strip_prefix("k_f2 = "))
        .unwrap()
        .parse()
        .unwrap();
    let default = vibromap::model::Params::default().eliminators.k_f2;
    assert!(
        (k - default).abs() > 1e3,
        "k_f2 {k} is the default {default}"
    );
}
