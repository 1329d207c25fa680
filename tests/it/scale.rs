//! A study of many cheap instances (issue 19): chunks sized by work stay few and bounded, the
//! record grows by one line per chunk, the write phase streams every row into results.csv and
//! points.csv, report.html draws a bounded, thinned view and says what it left out, and the dry
//! run accounts for the bookkeeping and the disk. The long runs (10⁴–10⁷ instances) are in
//! `benches/scale/` and BENCHMARKS.md.

use crate::common;
use common::{ok, run};
use vibromap::study::record::journal::Journal;

/// 300 ω × 30 feed masses × 2 eccentricities = 18 000 instances of 126 steps each.
const MANY: &str = r#"
name = "many"
backend = "cpu"
t_settle = 0.002
t_average = 0.002
settle_window = 0.0

[axes]
omega = { from = 120.0, to = 160.0, steps = 300 }
feed_mass = { from = 5.0, to = 55.0, steps = 30 }
eccentricity = [0.08, 0.09]
"#;

#[test]
fn a_study_of_many_cheap_instances_has_few_chunks_a_full_table_and_a_bounded_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("many.toml"), MANY).unwrap();
    ok(&run(&["study", "many.toml", "--out", "s", "--quiet"], d));
    let s = d.join("s");
    let j = Journal::load(&s).unwrap().unwrap();
    assert_eq!(j.chunk_size, None, "sized by work by default");
    assert!(j.all_chunks_done() && j.results.is_some());
    // A first chunk of 8 per thread, then chunks grown from the measured rate: far fewer than
    // the 18 000 / 16 chunks of a fixed default, and one log line each.
    assert!(
        j.chunks.len() >= 2 && j.chunks.len() <= 40,
        "{} chunks: {:?}",
        j.chunks.len(),
        j.chunks.iter().map(|c| c.count).collect::<Vec<_>>()
    );
    let log = std::fs::read_to_string(s.join("journal.log")).unwrap();
    assert_eq!(log.lines().count(), j.chunks.len());
    let files = std::fs::read_dir(s.join("chunks")).unwrap().count();
    assert_eq!(files, j.chunks.len());
    // Every row and every point is in the tables.
    let lines = |f: &str| std::fs::read_to_string(s.join(f)).unwrap().lines().count();
    assert_eq!(lines("results.csv"), 18_001);
    assert_eq!(lines("points.csv"), 18_001);
    // The page: bounded, and saying what it thinned and capped.
    let page = std::fs::read_to_string(s.join("report.html")).unwrap();
    assert!(
        page.len() < 10_000_000,
        "report.html is {} bytes",
        page.len()
    );
    assert!(
        page.contains("every 3rd ω value (100 of 300)")
            && page.contains("every 3rd feed mass value (10 of 30)"),
        "the thinning is stated"
    );
    assert!(page.contains("The first 500 of 18000 points"));
    let rows = page.matches("<tr").count();
    assert!(rows < 900, "{rows} table rows in the page");
    // Regenerated from the files alone, the page is the same.
    let before = page.clone();
    ok(&run(&["report", "s"], d));
    assert_eq!(
        std::fs::read_to_string(s.join("report.html")).unwrap(),
        before
    );
}

#[test]
fn the_dry_run_counts_the_bookkeeping_and_the_disk() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("many.toml"), MANY).unwrap();
    let o = run(&["study", "many.toml", "--out", "s", "--dry-run"], d);
    ok(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("bookkeeping") && out.contains("chunks)") && out.contains("GB free there"),
        "{out}"
    );
    assert!(
        !d.join("s").exists(),
        "a dry run touches no output directory"
    );
}
