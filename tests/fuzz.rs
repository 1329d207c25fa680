//! Property-based fuzzing of every parser of user or on-disk input (issue 12): the study-file
//! parser, the scenario parser, the journal loader and the results reader. Arbitrary bytes and
//! mutations of the shipped, valid files must never panic, never allocate without bound, and
//! always end in `Ok` or a named error (a non-empty message).
//!
//! Cases per property: `PROPTEST_CASES` if set (e.g. `PROPTEST_CASES=100000` for a long run),
//! else [`DEFAULT_CASES`]. An allocation beyond [`ALLOC_LIMIT`] aborts the test binary with a
//! message, so "allocates unboundedly" is a failure, not a machine that swaps. The counts and the
//! finds are recorded in docs/BAD-INPUT.md.

use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use vibromap::control::scenario::Scenario;
use vibromap::engine::Stats;
use vibromap::engine::Status;
use vibromap::output::results::{csv_bytes, parse_results, read_results, results_csv, ResultRow};
use vibromap::study::record::journal::Journal;
use vibromap::study::{Study, MAX_INSTANCES};

/// Cases per property when `PROPTEST_CASES` is not set: 8 properties × 1000 = 8000 in CI (a few
/// seconds).
const DEFAULT_CASES: u32 = 1000;

/// The largest single allocation a parser may make on fuzzed input (256 MiB).
const ALLOC_LIMIT: usize = 256 << 20;

struct Bounded;

unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if l.size() > ALLOC_LIMIT {
            too_big(l.size());
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        if new > ALLOC_LIMIT {
            too_big(new);
        }
        System.realloc(p, l, new)
    }
}

fn too_big(_size: usize) -> ! {
    // No allocation here: write the message with the raw syscall, then abort.
    let text = b"fuzz: an allocation beyond the 256 MiB limit was requested (unbounded allocation on fuzzed input)\n";
    unsafe {
        libc::write(2, text.as_ptr().cast(), text.len());
    }
    std::process::abort()
}

#[global_allocator]
static GLOBAL: Bounded = Bounded;

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    ProptestConfig {
        cases,
        // Found cases are kept in tests/fuzz.proptest-regressions and replayed first.
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::Direct(
                "tests/fuzz.proptest-regressions",
            ),
        )),
        ..ProptestConfig::default()
    }
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shipped(dir: &str) -> Vec<String> {
    let mut v: Vec<(PathBuf, String)> = std::fs::read_dir(repo().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| (p.clone(), std::fs::read_to_string(&p).unwrap()))
        .collect();
    v.sort();
    v.into_iter().map(|(_, t)| t).collect()
}

fn studies() -> &'static [String] {
    static S: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    S.get_or_init(|| shipped("studies"))
}

fn scenarios() -> &'static [String] {
    static S: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        shipped("studies/scenarios")
            .into_iter()
            .filter(|t| !t.contains("[[curves]]") && !t.contains("curves ="))
            .collect()
    })
}

/// Values that break things: extremes, non-finite, wrong types, huge counts.
fn hostile_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e-300".to_string()),
        Just("1e300".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("4294967295".to_string()),
        Just("9223372036854775807".to_string()),
        Just("\"x\"".to_string()),
        Just("\"../../x\"".to_string()),
        Just("[]".to_string()),
        Just("[1.0, 1.0]".to_string()),
        Just("{ from = 1, to = 1, steps = 4294967295 }".to_string()),
        Just("{ from = 1, to = 2, steps = 1 }".to_string()),
        Just("{ from = 1, to = 2, step = 0.5 }".to_string()),
        Just("true".to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<u32>().prop_map(|v| v.to_string()),
        "[a-z_]{0,8}".prop_map(|s| format!("\"{s}\"")),
    ]
}

/// One mutation of a valid TOML text, line-wise: replace a value, drop, duplicate or cut a
/// line, insert a key or a table.
#[derive(Debug, Clone)]
enum Mutation {
    Replace(usize, String),
    Drop(usize),
    Duplicate(usize),
    Truncate(usize),
    Insert(usize, String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (any::<usize>(), hostile_value()).prop_map(|(i, v)| Mutation::Replace(i, v)),
        1 => any::<usize>().prop_map(Mutation::Drop),
        1 => any::<usize>().prop_map(Mutation::Duplicate),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        2 => (
            any::<usize>(),
            prop_oneof![
                ("[a-z_]{1,12}", hostile_value()).prop_map(|(k, v)| format!("{k} = {v}")),
                hostile_value().prop_map(|v| format!("replicas = {v}")),
                hostile_value().prop_map(|v| format!("dt = {v}")),
                hostile_value().prop_map(|v| format!("t_settle = {v}")),
                hostile_value().prop_map(|v| format!("name = {v}")),
                hostile_value().prop_map(|v| format!("omega = {v}")),
                hostile_value().prop_map(|v| format!("feed_mass = {v}")),
                hostile_value().prop_map(|v| format!("duration = {v}")),
                hostile_value().prop_map(|v| format!("record_every = {v}")),
                Just("[axes]".to_string()),
                Just("[params.feed]".to_string()),
                Just("[params.feed]\nlayers = 4294967295".to_string()),
                Just("[params.feed]\ncolumns = 100000000".to_string()),
            ]
        )
            .prop_map(|(i, l)| Mutation::Insert(i, l)),
    ]
}

fn apply(text: &str, muts: &[Mutation]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for m in muts {
        let n = lines.len().max(1);
        match m {
            Mutation::Replace(i, v) => {
                if let Some(l) = lines.get_mut(i % n) {
                    if let Some((k, _)) = l.split_once('=') {
                        *l = format!("{k}= {v}");
                    }
                }
            }
            Mutation::Drop(i) => {
                if !lines.is_empty() {
                    lines.remove(i % n);
                }
            }
            Mutation::Duplicate(i) => {
                if let Some(l) = lines.get(i % n).cloned() {
                    lines.insert(i % n, l);
                }
            }
            Mutation::Truncate(i) => {
                if let Some(l) = lines.get_mut(i % n) {
                    let cut = i % (l.len() + 1);
                    let mut c = cut;
                    while !l.is_char_boundary(c) {
                        c -= 1;
                    }
                    l.truncate(c);
                }
            }
            Mutation::Insert(i, s) => lines.insert(i % (lines.len() + 1), s.clone()),
        }
    }
    lines.join("\n")
}

/// Parse a study text: Ok within the limits, or a named error.
fn check_study(text: &str) {
    match Study::from_toml_str(text, "fuzz") {
        Ok(s) => {
            assert!(s.len() as u64 <= MAX_INSTANCES, "{} instances", s.len());
            assert!(s.timing.total_steps() as f64 <= 1.01e10);
            assert!(!s.name.is_empty() && !s.name.contains('/'));
            // Lazy enumeration of the first and last instance must be in range.
            let _ = s.instance(0);
            let _ = s.instance(s.len() - 1);
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "an empty error message"),
    }
}

fn check_scenario(text: &str) {
    let base = repo().join("studies/scenarios");
    match Scenario::from_toml_str(text, "fuzz", &base, None) {
        Ok(sc) => {
            assert!(sc.steps() as f64 + sc.warmup_steps() as f64 <= 1.01e10);
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "an empty error message"),
    }
}

fn check_journal(dir: &Path, bytes: &[u8]) {
    std::fs::write(dir.join("journal.json"), bytes).unwrap();
    match Journal::load(dir) {
        Ok(Some(j)) => {
            // What every caller asks first must be cheap and in range.
            let _ = j.instances_done();
            let _ = j.all_chunks_done();
            assert!(j.instances_done() <= j.instances);
            let _ = j.missing_ranges();
            let _ = j.verify(dir);
        }
        Ok(None) => panic!("journal.json exists, so load must not say there is none"),
        Err(e) => assert!(!e.0.trim().is_empty()),
    }
}

fn check_results(dir: &Path, bytes: &[u8]) {
    let p = dir.join("results.csv");
    std::fs::write(&p, bytes).unwrap();
    if let Err(e) = read_results(&p) {
        assert!(!format!("{e:#}").trim().is_empty());
    }
}

/// A real, small journal and results.csv to mutate.
fn valid_journal_and_results() -> &'static (Vec<u8>, Vec<u8>) {
    static S: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        let study = Study::from_toml_str(&studies()[0], "seed").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::new(&study, None, study.len(), Some(4));
        j.save(dir.path()).unwrap();
        let journal = std::fs::read(dir.path().join("journal.json")).unwrap();
        let rows: Vec<ResultRow> = study
            .instances_iter()
            .take(6)
            .map(|i| ResultRow::new(&i, &Stats::diverged()))
            .collect();
        (journal, csv_bytes(&rows).unwrap())
    })
}

/// Byte-level mutations: flip, insert, delete, cut.
fn mutate_bytes(seed: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for &(pos, byte, kind) in edits {
        let n = b.len() + 1;
        let i = pos % n;
        match kind % 4 {
            0 if i < b.len() => b[i] = byte,
            1 => b.insert(i, byte),
            2 if i < b.len() => {
                b.remove(i);
            }
            3 => b.truncate(i),
            _ => {}
        }
    }
    b
}

/// Textual JSON mutations: numbers replaced with extremes.
fn mutate_json_numbers(seed: &str, picks: &[(usize, String)]) -> String {
    let mut s = seed.to_string();
    for (k, v) in picks {
        let spots: Vec<(usize, usize)> = {
            let b = s.as_bytes();
            let mut out = Vec::new();
            let mut i = 0;
            while i < b.len() {
                if b[i].is_ascii_digit() {
                    let st = i;
                    while i < b.len() && (b[i].is_ascii_digit() || b"eE.-+".contains(&b[i])) {
                        i += 1;
                    }
                    out.push((st, i));
                } else {
                    i += 1;
                }
            }
            out
        };
        if spots.is_empty() {
            break;
        }
        let (a, e) = spots[k % spots.len()];
        s.replace_range(a..e, v);
    }
    s
}

fn json_number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("1".to_string()),
        Just("18446744073709551615".to_string()),
        Just("9223372036854775807".to_string()),
        Just("4294967295".to_string()),
        Just("1e308".to_string()),
        Just("-1".to_string()),
        any::<u64>().prop_map(|v| v.to_string()),
        any::<u32>().prop_map(|v| v.to_string()),
    ]
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn study_parser_survives_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        check_study(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn study_parser_survives_mutated_valid_files(
        which in any::<usize>(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let s = studies();
        check_study(&apply(&s[which % s.len()], &muts));
    }

    #[test]
    fn scenario_parser_survives_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        check_scenario(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn scenario_parser_survives_mutated_valid_files(
        which in any::<usize>(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let s = scenarios();
        check_scenario(&apply(&s[which % s.len()], &muts));
    }

    #[test]
    fn journal_loader_survives_arbitrary_and_mutated_bytes(
        random in proptest::collection::vec(any::<u8>(), 0..1024),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 0..8),
        use_seed in any::<bool>(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let bytes = if use_seed { mutate_bytes(&valid_journal_and_results().0, &edits) } else { random };
        check_journal(dir.path(), &bytes);
    }

    #[test]
    fn journal_loader_survives_extreme_numbers(
        picks in proptest::collection::vec((any::<usize>(), json_number()), 1..4),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let seed = String::from_utf8(valid_journal_and_results().0.clone()).unwrap();
        check_journal(dir.path(), mutate_json_numbers(&seed, &picks).as_bytes());
    }

    #[test]
    fn results_reader_survives_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let dir = tempfile::tempdir().unwrap();
        check_results(dir.path(), &bytes);
    }

    #[test]
    fn results_reader_survives_mutated_valid_files(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..10),
    ) {
        let dir = tempfile::tempdir().unwrap();
        check_results(dir.path(), &mutate_bytes(&valid_journal_and_results().1, &edits));
    }

    /// A study read back from the journal and the manifest it was recorded in resolves to the
    /// same study: the same fingerprint, the same serialised form, the same instances.
    #[test]
    fn a_study_read_back_from_its_journal_and_manifest_is_the_same_study(
        which in any::<usize>(),
        muts in proptest::collection::vec(mutation(), 0..3),
        picks in proptest::collection::vec(any::<u64>(), 3),
    ) {
        let s = studies();
        let Ok(study) = Study::from_toml_str(&apply(&s[which % s.len()], &muts), "fuzz") else {
            return Ok(());
        };
        let dir = tempfile::tempdir().unwrap();
        Journal::new(&study, None, study.len(), Some(4)).save(dir.path()).unwrap();
        let from_journal = Journal::load(dir.path()).unwrap().unwrap().study;
        let manifest = serde_json::json!({ "study": &study }).to_string();
        let from_manifest: Study =
            serde_json::from_value(serde_json::from_str::<serde_json::Value>(&manifest).unwrap()["study"].clone())
                .unwrap();
        for back in [&from_journal, &from_manifest] {
            prop_assert_eq!(
                vibromap::study::record::journal::fingerprint(back),
                vibromap::study::record::journal::fingerprint(&study)
            );
            prop_assert_eq!(serde_json::to_value(back).unwrap(), serde_json::to_value(&study).unwrap());
            prop_assert_eq!(back.len(), study.len());
            for p in &picks {
                let i = (*p % study.len() as u64) as usize;
                prop_assert_eq!(back.instance(i), study.instance(i));
            }
        }
    }

    /// A results table written and read back is the table written: every value to the bit
    /// (NaN as NaN), the design columns included.
    #[test]
    fn a_results_table_written_and_read_is_equal(
        rows in proptest::collection::vec(
            (any::<u32>(), proptest::collection::vec(any::<f64>(), 18), 0usize..3, any::<bool>(), proptest::collection::vec(any::<f64>(), 2)),
            1..20,
        ),
        design in 0usize..3,
    ) {
        let keys: Vec<String> = ["eliminators.k_f2", "feed.friction"][..design.min(2)]
            .iter()
            .map(|k| k.to_string())
            .collect();
        let table: Vec<ResultRow> = rows
            .iter()
            .enumerate()
            .map(|(i, (replica, v, status, settled, d))| ResultRow {
                index: i,
                omega_ss: v[0],
                feed_mass: v[1],
                eccentricity: v[2],
                replica: *replica,
                phi0: v[3],
                status: Status::ALL[*status],
                velocity_mean: v[4],
                velocity_stderr: v[5],
                velocity_first_half: v[6],
                velocity_second_half: v[7],
                phidot_mean: v[8],
                amp_x: v[9],
                amp_y: v[10],
                vibration_angle_deg: v[11],
                elim1_amp: v[12],
                elim2_amp: v[13],
                throw_coefficient: v[14],
                foundation_force_peak: v[15],
                settled: *settled,
                settle_time: v[16],
                average_time: v[17],
                average_target_met: [None, Some(false), Some(true)][i % 3],
                design: d[..keys.len()].to_vec(),
            })
            .collect();
        let bytes = results_csv(&keys, &table).unwrap();
        let (back_keys, back) = parse_results(csv::Reader::from_reader(bytes.as_slice()), "fuzz").unwrap();
        prop_assert_eq!(&back_keys, &keys);
        prop_assert_eq!(back.len(), table.len());
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for (a, b) in table.iter().zip(&back) {
            let va = serde_json::to_value(a).unwrap();
            prop_assert_eq!(a.index, b.index);
            prop_assert_eq!(a.replica, b.replica);
            prop_assert_eq!(a.status, b.status);
            prop_assert_eq!(a.settled, b.settled);
            prop_assert_eq!(a.average_target_met, b.average_target_met);
            let fa = [a.omega_ss, a.feed_mass, a.eccentricity, a.phi0, a.velocity_mean, a.velocity_stderr, a.velocity_first_half, a.velocity_second_half, a.phidot_mean, a.amp_x, a.amp_y, a.vibration_angle_deg, a.elim1_amp, a.elim2_amp, a.throw_coefficient, a.foundation_force_peak, a.settle_time, a.average_time];
            let fb = [b.omega_ss, b.feed_mass, b.eccentricity, b.phi0, b.velocity_mean, b.velocity_stderr, b.velocity_first_half, b.velocity_second_half, b.phidot_mean, b.amp_x, b.amp_y, b.vibration_angle_deg, b.elim1_amp, b.elim2_amp, b.throw_coefficient, b.foundation_force_peak, b.settle_time, b.average_time];
            for (k, (x, y)) in fa.iter().zip(&fb).enumerate() {
                prop_assert!(same(*x, *y), "column {} of {}: wrote {:e}, read {:e}", k, va, x, y);
            }
            prop_assert_eq!(a.design.len(), b.design.len());
            for (x, y) in a.design.iter().zip(&b.design) {
                prop_assert!(same(*x, *y), "design value: wrote {:e}, read {:e}", x, y);
            }
        }
    }
}
