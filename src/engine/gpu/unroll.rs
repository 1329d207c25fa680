//! Loop unrolling of the kernel's WGSL at shader-generation time.
//!
//! NVIDIA's compiler keeps a private array in registers only when every index into it is a
//! constant after its own unrolling; naga emits loops with no unroll hint, so the feed state and
//! the column solve's arrays would live in local memory. The feed shape (columns × layers) is a
//! compile-time header of every kernel, so the loops over layers, columns, the body's six
//! coordinates and the statistics' batches have constant trip counts: this module rewrites
//!
//! ```text
//! for (var j = 0u; j < N_LAYERS; j++) { BODY }
//! ```
//!
//! into `{ let j: u32 = 0u; BODY } { let j: u32 = 1u; BODY } …`, innermost loops first. A loop
//! is unrolled only when its bound is a literal or one of the named constants given and its body
//! holds no `break` or `continue` (those stay loops; the kernel's loops that end early — active-set
//! passes, Gauss–Seidel sweeps, the step loop — are of that kind or have a run-time bound).

use std::collections::HashMap;

/// Largest trip count unrolled: a bound above it leaves the loop as it is.
pub const MAX_UNROLL: u32 = 64;

/// `src` with every unrollable counted loop unrolled; `consts` gives the values of named bounds.
pub fn unroll(src: &str, consts: &HashMap<&str, u32>) -> String {
    let mut out = String::with_capacity(src.len() * 4);
    let mut rest = src;
    while let Some(at) = rest.find("for (") {
        out.push_str(&rest[..at]);
        let tail = &rest[at..];
        match parse_loop(tail, consts) {
            Some(lp) => {
                let body = unroll(lp.body, consts);
                if body.contains("break") || body.contains("continue") {
                    out.push_str(&tail[..lp.body_start]);
                    out.push_str(&body);
                    out.push('}');
                } else {
                    for value in lp.from..lp.to {
                        out.push_str(&format!("{{ let {}: u32 = {value}u;", lp.var));
                        out.push_str(&body);
                        out.push('}');
                    }
                }
                rest = &tail[lp.end..];
            }
            None => {
                // Not a counted loop: copy its header and go on inside it.
                out.push_str("for (");
                rest = &tail["for (".len()..];
            }
        }
    }
    out.push_str(rest);
    out
}

struct Loop<'a> {
    var: &'a str,
    from: u32,
    to: u32,
    /// Byte offset of the body's first character (after `{`) in the loop's text.
    body_start: usize,
    body: &'a str,
    /// Byte offset just after the closing `}`.
    end: usize,
}

/// `for (var NAME = Au; NAME < BOUND; NAME++) {` … `}` at the start of `s`.
fn parse_loop<'a>(s: &'a str, consts: &HashMap<&str, u32>) -> Option<Loop<'a>> {
    let header_end = s.find(')')?;
    let header = s["for (".len()..header_end].trim();
    let mut parts = header.split(';').map(str::trim);
    let init = parts.next()?.strip_prefix("var ")?;
    let (var, from) = init.split_once('=')?;
    let var = var.trim();
    let from = literal_u32(from.trim())?;
    let cond = parts.next()?;
    let (lhs, bound) = cond.split_once('<')?;
    if lhs.trim() != var || bound.starts_with('=') {
        return None;
    }
    let bound = bound.trim();
    let to = literal_u32(bound).or_else(|| consts.get(bound).copied())?;
    if parts.next()? != format!("{var}++") || parts.next().is_some() {
        return None;
    }
    if to > MAX_UNROLL || !var.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return None;
    }
    let open = header_end + s[header_end..].find('{')?;
    if !s[header_end + 1..open].trim().is_empty() {
        return None;
    }
    let mut depth = 0usize;
    for (i, c) in s[open..].char_indices() {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    let close = open + i;
                    return Some(Loop {
                        var,
                        from,
                        to,
                        body_start: open + 1,
                        body: &s[open + 1..close],
                        end: close + 1,
                    });
                }
            }
            _ => {}
        }
    }
    None
}

fn literal_u32(s: &str) -> Option<u32> {
    s.strip_suffix('u')?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn consts() -> HashMap<&'static str, u32> {
        HashMap::from([("N", 3)])
    }

    #[test]
    fn counted_loops_become_blocks_with_the_index_bound_to_a_constant() {
        let src = "fn f() { for (var j = 0u; j < N; j++) { a[j] = j; } }";
        assert_eq!(
            unroll(src, &consts()),
            "fn f() { { let j: u32 = 0u; a[j] = j; }{ let j: u32 = 1u; a[j] = j; }{ let j: u32 = 2u; a[j] = j; } }"
        );
    }

    #[test]
    fn nested_loops_unroll_and_other_loops_stay() {
        let src = "for (var k = 1u; k < 3u; k++) { for (var j = 0u; j < N; j++) { x += k * j; } } \
                   for (; s < run.n; s++) { y(); } for (var p = 0u; p < N; p++) { if z { break; } }";
        let out = unroll(src, &consts());
        assert_eq!(out.matches("let k: u32").count(), 2);
        assert_eq!(out.matches("let j: u32").count(), 6);
        assert!(out.contains("for (; s < run.n; s++) { y(); }"));
        assert!(out.contains("for (var p = 0u; p < N; p++) { if z { break; } }"));
    }

    #[test]
    fn unknown_bounds_and_other_shapes_are_left_alone() {
        for src in [
            "for (var j = 0u; j < M; j++) { a[j] = 0.0; }",
            "for (var j = 0u; j <= N; j++) { a[j] = 0.0; }",
            "for (var t = 0u; t + 1u < N; t++) { g(); }",
            "for (var j = 0u; j < 100u; j++) { a[j] = 0.0; }",
        ] {
            assert_eq!(unroll(src, &consts()), src);
        }
    }
}

/// The generated kernel compiled to SPIR-V (naga, in process): no access chain into a
/// private or function-local variable (the instance's state, the column solve's arrays, the
/// statistics) may use a non-constant index, for either precision, scheme code or contact law
/// (they are run-time branches of one module per feed shape).
#[cfg(test)]
mod spirv {
    use crate::engine::gpu::{shader_source, Precision};
    use std::collections::{HashMap, HashSet};
    use wgpu::naga;

    const OP_NAME: u32 = 5;
    const OP_CONSTANT_TRUE: u32 = 41;
    const OP_CONSTANT_FALSE: u32 = 42;
    const OP_CONSTANT: u32 = 43;
    const OP_CONSTANT_COMPOSITE: u32 = 44;
    const OP_CONSTANT_NULL: u32 = 46;
    const OP_VARIABLE: u32 = 59;
    const OP_ACCESS_CHAIN: u32 = 65;
    const OP_IN_BOUNDS_ACCESS_CHAIN: u32 = 66;
    const OP_IADD: u32 = 128;
    const OP_ISUB: u32 = 130;
    const OP_IMUL: u32 = 132;
    const OP_UDIV: u32 = 134;
    const OP_UMOD: u32 = 137;
    const OP_SELECT: u32 = 169;
    const STORAGE_PRIVATE: u32 = 6;
    const STORAGE_FUNCTION: u32 = 7;

    /// WGSL to SPIR-V with debug names, through naga's front end, validator and SPIR-V back end.
    fn spirv_of(src: &str) -> Vec<u32> {
        let module = naga::front::wgsl::parse_str(src).expect("the WGSL parses");
        let info = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .expect("the module validates");
        let options = naga::back::spv::Options {
            flags: naga::back::spv::WriterFlags::DEBUG,
            ..Default::default()
        };
        naga::back::spv::write_vec(&module, &info, &options, None).expect("SPIR-V is written")
    }

    fn spirv(precision: Precision, columns: u32, layers: u32) -> Vec<u32> {
        spirv_of(&shader_source(precision, columns, layers))
    }

    /// Names of the private/function variables indexed with a non-constant index.
    fn dynamically_indexed(words: &[u32]) -> Vec<String> {
        let mut names: HashMap<u32, String> = HashMap::new();
        let mut constants = HashSet::new();
        let mut local_pointers: HashMap<u32, u32> = HashMap::new(); // pointer → its variable
        let mut found = Vec::new();
        let mut at = 5;
        while at < words.len() {
            let count = (words[at] >> 16) as usize;
            let op = words[at] & 0xffff;
            let w = &words[at..at + count];
            match op {
                OP_NAME => {
                    let bytes: Vec<u8> = w[2..].iter().flat_map(|x| x.to_le_bytes()).collect();
                    let name = String::from_utf8_lossy(&bytes)
                        .trim_end_matches('\0')
                        .to_string();
                    names.insert(w[1], name);
                }
                OP_CONSTANT_TRUE
                | OP_CONSTANT_FALSE
                | OP_CONSTANT
                | OP_CONSTANT_COMPOSITE
                | OP_CONSTANT_NULL => {
                    constants.insert(w[2]);
                }
                OP_VARIABLE if w[3] == STORAGE_PRIVATE || w[3] == STORAGE_FUNCTION => {
                    local_pointers.insert(w[2], w[2]);
                }
                // Integer arithmetic and selects whose operands are all constants fold to
                // constants in any driver compiler (the unrolled code's j - 1u, k * N + j).
                OP_IADD | OP_ISUB | OP_IMUL | OP_UDIV | OP_UMOD | OP_SELECT
                    if w[3..].iter().all(|i| constants.contains(i)) =>
                {
                    constants.insert(w[2]);
                }
                OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN => {
                    if let Some(&var) = local_pointers.get(&w[3]) {
                        local_pointers.insert(w[2], var);
                        if w[4..].iter().any(|i| !constants.contains(i)) {
                            let name = names.get(&var).cloned().unwrap_or(format!("%{var}"));
                            if !found.contains(&name) {
                                found.push(name);
                            }
                        }
                    }
                }
                _ => {}
            }
            at += count.max(1);
        }
        found
    }

    #[test]
    fn no_private_array_is_indexed_with_a_run_time_index() {
        for precision in [Precision::F32, Precision::F64] {
            for (columns, layers) in [(5, 4), (1, 1), (3, 2)] {
                let found = dynamically_indexed(&spirv(precision, columns, layers));
                assert!(
                    found.is_empty(),
                    "{} kernel for {columns}x{layers}: run-time indices into {found:?}",
                    precision.name()
                );
            }
        }
    }

    const OP_TYPE_BOOL: u32 = 20;
    const OP_TYPE_INT: u32 = 21;
    const OP_TYPE_FLOAT: u32 = 22;
    const OP_TYPE_VECTOR: u32 = 23;
    const OP_TYPE_ARRAY: u32 = 28;
    const OP_TYPE_STRUCT: u32 = 30;
    const OP_TYPE_POINTER: u32 = 32;
    const OP_FUNCTION: u32 = 54;
    const OP_FUNCTION_CALL: u32 = 57;
    const OP_ENTRY_POINT: u32 = 15;

    /// Per entry point: the 32-bit words of named per-invocation storage it can hold at once,
    /// an upper bound on the loop-carried words (the unrolled kernel indexes all of them with
    /// constants, so on NVIDIA they are registers, issue 21 item 3): every Private variable
    /// (module scope: the instance's state, parameters, statistics, the column solve's arrays)
    /// plus the largest sum of Function variables along any call path from the entry point.
    /// SSA temporaries are not counted (they are bounded by the expression depth, not by the
    /// model), nor does the count know that a phase leaves some storage dead.
    pub(crate) fn resident_words(words: &[u32]) -> HashMap<String, u64> {
        let mut names: HashMap<u32, String> = HashMap::new();
        let mut size: HashMap<u32, u64> = HashMap::new(); // type → 32-bit words
        let mut pointee: HashMap<u32, u32> = HashMap::new(); // pointer type → pointee type
        let mut constant_value: HashMap<u32, u64> = HashMap::new();
        let mut entry_points: Vec<(u32, String)> = Vec::new();
        let mut private: u64 = 0;
        let mut locals: HashMap<u32, u64> = HashMap::new(); // function → its Function words
        let mut calls: HashMap<u32, Vec<u32>> = HashMap::new();
        let mut current: Option<u32> = None;
        let mut at = 5;
        while at < words.len() {
            let count = (words[at] >> 16) as usize;
            let op = words[at] & 0xffff;
            let w = &words[at..at + count];
            match op {
                OP_NAME => {
                    let bytes: Vec<u8> = w[2..].iter().flat_map(|x| x.to_le_bytes()).collect();
                    let name = String::from_utf8_lossy(&bytes)
                        .trim_end_matches('\0')
                        .to_string();
                    names.insert(w[1], name);
                }
                OP_ENTRY_POINT => {
                    let bytes: Vec<u8> = w[3..].iter().flat_map(|x| x.to_le_bytes()).collect();
                    let name = String::from_utf8_lossy(&bytes);
                    let name = name.split('\0').next().unwrap_or("").to_string();
                    entry_points.push((w[2], name));
                }
                OP_TYPE_BOOL => {
                    size.insert(w[1], 1);
                }
                OP_TYPE_INT | OP_TYPE_FLOAT => {
                    size.insert(w[1], (w[2] as u64).div_ceil(32));
                }
                OP_TYPE_VECTOR => {
                    size.insert(w[1], size.get(&w[2]).copied().unwrap_or(0) * w[3] as u64);
                }
                OP_TYPE_ARRAY => {
                    let n = constant_value.get(&w[3]).copied().unwrap_or(0);
                    size.insert(w[1], size.get(&w[2]).copied().unwrap_or(0) * n);
                }
                OP_TYPE_STRUCT => {
                    size.insert(
                        w[1],
                        w[2..]
                            .iter()
                            .map(|m| size.get(m).copied().unwrap_or(0))
                            .sum(),
                    );
                }
                OP_TYPE_POINTER => {
                    pointee.insert(w[1], w[3]);
                }
                OP_CONSTANT => {
                    constant_value.insert(w[2], w[3] as u64);
                }
                OP_VARIABLE if w[3] == STORAGE_PRIVATE || w[3] == STORAGE_FUNCTION => {
                    let words = pointee
                        .get(&w[1])
                        .and_then(|t| size.get(t))
                        .copied()
                        .unwrap_or(0);
                    match (w[3], current) {
                        (STORAGE_PRIVATE, _) => private += words,
                        (_, Some(f)) => *locals.entry(f).or_default() += words,
                        _ => {}
                    }
                }
                OP_FUNCTION => {
                    current = Some(w[2]);
                    locals.entry(w[2]).or_default();
                }
                OP_FUNCTION_CALL => {
                    if let Some(f) = current {
                        calls.entry(f).or_default().push(w[3]);
                    }
                }
                _ => {}
            }
            at += count.max(1);
        }
        // WGSL forbids recursion, so the call graph is a DAG.
        fn deepest(
            f: u32,
            locals: &HashMap<u32, u64>,
            calls: &HashMap<u32, Vec<u32>>,
            memo: &mut HashMap<u32, u64>,
        ) -> u64 {
            if let Some(&d) = memo.get(&f) {
                return d;
            }
            let below = calls
                .get(&f)
                .map(|c| {
                    c.iter()
                        .map(|&g| deepest(g, locals, calls, memo))
                        .max()
                        .unwrap_or(0)
                })
                .unwrap_or(0);
            let d = locals.get(&f).copied().unwrap_or(0) + below;
            memo.insert(f, d);
            d
        }
        let mut memo = HashMap::new();
        entry_points
            .into_iter()
            .map(|(f, name)| (name, private + deepest(f, &locals, &calls, &mut memo)))
            .collect()
    }

    /// Named per-invocation storage of the engine's kernel (entry point `main`), in 32-bit
    /// words, per variant: (precision, columns, layers, with averaging, with the averaging
    /// cells) and the bound it must not exceed. Issue 21, f32 5 × 4: 531 words before the
    /// round, 566 after it (+40 for the
    /// trial forces that the one-pass commit keeps, 2 · layers words; −5 for the commit trough
    /// the old kernel held); 526 at the start of round 3 (1981a68) and after it (the live lists
    /// are storage bindings, not private words), the bounds lowered to that. Round 4: 467 (the
    /// averaging sums, 59 words in f32 and 118 in f64, stay in the `stats` binding and
    /// stats_push updates them there one Kahan pair at a time; the private `st` is LoopStats),
    /// then 428 (the trial forces in workgroup memory [word][lane], 40 words, and `lane`, 1;
    /// f64 5 × 4 keeps them private: 20 KiB per workgroup is over the guaranteed 16).
    /// Round 5: +4 in every variant (432, 866, 156, 234), no real among them: the body–feed pass
    /// loop that replaced the `if` around the second pass (its counter, its done flag, and the
    /// `loop_bound` vec2<u32> naga adds to every loop it emits), so that llvmpipe and a warp
    /// skip the second pass where no lane needs it (docs/GPU.md "Batch constants").
    /// The averaging cells (WITH_CELLS, issue 33) add none: their state is part of the sums in
    /// the `stats` binding, and cells_push's locals are fewer than the step's deepest path's.
    /// The settle detector's sub-windows (issue 33 item 6, under a precision target) add 6 words
    /// in f32 and 10 in f64 to every variant (438, 876, 162, 240): four reals and two counters in
    /// LoopStats, which the step loop carries while an instance settles, as it carries the rest
    /// of the detector (docs/GPU.md "Averaging cells and the precision target").
    /// The bounds are the kernel's numbers now: any growth fails here and has to be argued for
    /// in docs/GPU.md. The settle pipeline counts the same as the full kernel: naga keeps the
    /// `if WITH_AVERAGING` branch, which a driver removes.
    const RESIDENT_BOUNDS: [(Precision, u32, u32, bool, bool, u64); 8] = [
        (Precision::F32, 5, 4, true, false, 438),
        (Precision::F32, 5, 4, false, false, 438),
        (Precision::F64, 5, 4, true, false, 876),
        (Precision::F64, 5, 4, false, false, 876),
        (Precision::F32, 1, 1, true, false, 162),
        (Precision::F32, 3, 2, true, false, 240),
        (Precision::F32, 5, 4, true, true, 438),
        (Precision::F64, 5, 4, true, true, 876),
    ];

    #[test]
    fn the_kernel_holds_no_more_words_per_invocation_than_recorded() {
        let mut report = Vec::new();
        let mut grew = Vec::new();
        for (precision, columns, layers, averaging, cells, bound) in RESIDENT_BOUNDS {
            let src = crate::engine::gpu::shader_source_form(
                precision,
                columns,
                layers,
                crate::engine::gpu::KernelForm {
                    unrolled: true,
                    averaging,
                    cells,
                    codes: crate::engine::gpu::abi::BatchCodes::VARIES,
                },
            );
            let words = resident_words(&spirv_of(&src));
            let main = words["main"];
            report.push(format!(
                "{} {columns}x{layers} averaging={averaging} cells={cells}: {main} words",
                precision.name()
            ));
            if main > bound {
                grew.push(format!(
                    "{} {columns}x{layers} averaging={averaging} cells={cells}: {main} > {bound}",
                    precision.name()
                ));
            }
        }
        eprintln!("{}", report.join("\n"));
        assert!(
            grew.is_empty(),
            "the kernel's per-invocation storage grew: {grew:?}"
        );
    }

    #[test]
    fn the_word_count_sees_private_arrays_and_the_deepest_call_path() {
        let words = spirv_of(
            "var<private> a: array<f32, 4>;\nvar<private> d: f64;\nfn g() -> f32 { var t: array<f32, 3>; t[0] = a[1]; return t[0]; }\nfn h() -> f32 { var u: vec2<f32>; u.x = a[0]; return u.x; }\n@compute @workgroup_size(1) fn main() { var s: u32 = 0u; a[0] = g() + h() + f32(s); d = 1.0; }",
        );
        // 4 + 2 private, main's 1, and the deeper callee's 3.
        assert_eq!(resident_words(&words)["main"], 4 + 2 + 1 + 3);
    }

    #[test]
    fn the_check_catches_a_run_time_index() {
        // Without unrolling, the loops index the feed state with their counters.
        let src = shader_source(Precision::F32, 5, 4);
        assert!(
            src.contains("let j: u32 = 3u;"),
            "the generated kernel is unrolled"
        );
        let words = spirv_of(
            "var<private> a: array<f32, 4>;\n@compute @workgroup_size(1) fn main() { for (var j = 0u; j < 4u; j++) { a[j] = 1.0; } }",
        );
        assert_eq!(dynamically_indexed(&words), vec!["a".to_string()]);
    }
}
