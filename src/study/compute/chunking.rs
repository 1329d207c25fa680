//! How much work one chunk holds. A chunk is what the engine computes between two durable
//! commits (its file and its line in journal.log), so its size trades the work a crash can lose
//! against the cost of committing: sized by work, a chunk takes about [`TARGET_CHUNK_S`] of
//! compute (the rate measured on the chunk before it), and no study has more than about
//! [`MAX_CHUNKS`] chunks whatever its size. `--chunk-size N` fixes the size instead (chunk `k`
//! is positions `kN .. (k+1)N`), as format-1 journals did.
//!
//! The chunk layout decides nothing about the numbers: an instance's result depends on its
//! parameters, phase and timing only, and results.csv is assembled in instance order.

use std::collections::VecDeque;
use std::ops::Range;

/// Compute per chunk aimed at when sized by work: a crash or a stop loses at most about this
/// much, and a commit (three fsyncs, milliseconds) costs well under 1 % of it.
pub const TARGET_CHUNK_S: f64 = 20.0;
/// A study's chunk count stays under about this many, however cheap its instances (each chunk
/// is a file): the smallest chunk is `instances / MAX_CHUNKS`.
pub const MAX_CHUNKS: usize = 2048;
/// A chunk grows at most this factor over the one before it, so that one noisy measurement
/// (a cold pipeline, a shared machine) cannot jump to a chunk of hours.
pub const MAX_GROWTH: f64 = 16.0;

/// The bounds one engine puts on a chunk sized by work.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sizing {
    /// The first chunk, before any rate is measured: what the engine runs at once.
    pub first: usize,
    /// Never fewer (the engine's parallelism; a GPU's smallest efficient batch).
    pub min: usize,
    /// Never more: the rows of a chunk are held in memory until it is committed.
    pub max: usize,
    pub target_s: f64,
}

impl Sizing {
    /// The CPU with `threads` workers: a first chunk of 8 instances per thread (as the fixed
    /// default was), at most 2^17 instances (about 60 MB of rows and statistics) in flight.
    pub fn cpu(threads: usize) -> Sizing {
        let t = threads.max(1);
        Sizing {
            first: 8 * t,
            min: t,
            max: 1 << 17,
            target_s: TARGET_CHUNK_S,
        }
    }

    /// A GPU: the first chunk is the old fixed batch (16 384), at most 2^19 instances (the
    /// engine splits a chunk into dispatches and buffers of its own sizes).
    pub fn gpu() -> Sizing {
        Sizing {
            first: 16_384,
            min: 1024,
            max: 1 << 19,
            target_s: TARGET_CHUNK_S,
        }
    }

    /// The size of the next chunk of a directory of `instances`, given the rate measured on the
    /// last one (`(instances, compute seconds)`), or none yet.
    pub fn next(&self, instances: usize, last: Option<(usize, f64)>) -> usize {
        let floor = instances.div_ceil(MAX_CHUNKS).max(1);
        let want = match last {
            None => self.first as f64,
            Some((n, s)) => {
                let rate = n as f64 / s.max(1e-6);
                (rate * self.target_s).min(n as f64 * MAX_GROWTH)
            }
        };
        let want = if want.is_finite() {
            want as usize
        } else {
            self.max
        };
        want.clamp(self.min.max(1), self.max.max(1)).max(floor)
    }
}

/// The chunks still to compute, one at a time: the gaps of the journal, cut by a fixed size
/// (aligned to it) or by [`Sizing`].
pub struct Planner {
    fixed: Option<usize>,
    sizing: Sizing,
    instances: usize,
    gaps: VecDeque<Range<usize>>,
    next_number: usize,
}

impl Planner {
    /// `gaps`: the positions no chunk covers, in order; `next_number`: the first number a chunk
    /// sized by work may take.
    pub fn new(
        fixed: Option<usize>,
        sizing: Sizing,
        instances: usize,
        gaps: Vec<Range<usize>>,
        next_number: usize,
    ) -> Planner {
        Planner {
            fixed,
            sizing,
            instances,
            gaps: gaps.into_iter().filter(|g| !g.is_empty()).collect(),
            next_number,
        }
    }

    /// Positions left to plan.
    pub fn left(&self) -> usize {
        self.gaps.iter().map(|g| g.len()).sum()
    }

    /// The next chunk's number and positions; `last` is the size and compute time of the chunk
    /// just finished (none for the first of a session).
    pub fn next(&mut self, last: Option<(usize, f64)>) -> Option<(usize, Range<usize>)> {
        let gap = self.gaps.front_mut()?;
        let (number, end) = match self.fixed {
            Some(cs) => {
                let k = gap.start / cs;
                (k, ((k + 1) * cs).min(gap.end))
            }
            None => {
                let n = self.sizing.next(self.instances, last);
                let mut end = gap.start.saturating_add(n).min(gap.end);
                // A remnant smaller than a tenth of a chunk rides along rather than costing a
                // commit of its own.
                if gap.end - end < n / 10 {
                    end = gap.end;
                }
                let k = self.next_number;
                self.next_number += 1;
                (k, end)
            }
        };
        let range = gap.start..end;
        gap.start = end;
        if gap.start >= gap.end {
            self.gaps.pop_front();
        }
        Some((number, range))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan_all(mut p: Planner, seconds_per_instance: f64) -> Vec<(usize, Range<usize>)> {
        let mut out = Vec::new();
        let mut last = None;
        while let Some((k, r)) = p.next(last) {
            last = Some((r.len(), r.len() as f64 * seconds_per_instance));
            out.push((k, r));
        }
        out
    }

    fn covers(chunks: &[(usize, Range<usize>)], gaps: &[Range<usize>]) {
        let mut got: Vec<usize> = chunks.iter().flat_map(|(_, r)| r.clone()).collect();
        got.sort_unstable();
        let want: Vec<usize> = gaps.iter().flat_map(|g| g.clone()).collect();
        assert_eq!(got, want, "every gap position exactly once");
    }

    #[test]
    fn chunks_sized_by_work_take_about_the_target_time_and_stay_few() {
        // Cheap instances (10⁷ of 1 ms each on 16 threads' worth of rate): the count bound rules.
        let n = 10_000_000;
        let chunks = plan_all(Planner::new(None, Sizing::cpu(16), n, vec![0..n], 0), 1e-7);
        covers(&chunks, &[0..n]);
        assert!(chunks.len() <= MAX_CHUNKS + 2, "{} chunks", chunks.len());
        // Expensive instances (2 s each): about TARGET_CHUNK_S per chunk after the first.
        let n = 10_000;
        let chunks = plan_all(Planner::new(None, Sizing::cpu(2), n, vec![0..n], 0), 2.0);
        covers(&chunks, &[0..n]);
        assert_eq!(
            chunks[0].1.len(),
            16,
            "the first chunk is the engine's batch"
        );
        for (_, r) in &chunks[1..chunks.len() - 1] {
            let s = r.len() as f64 * 2.0;
            assert!(
                (TARGET_CHUNK_S * 0.5..=TARGET_CHUNK_S * 1.5).contains(&s),
                "{s} s"
            );
        }
        // Numbers follow the order of planning.
        assert!(chunks.iter().enumerate().all(|(i, (k, _))| *k == i));
    }

    #[test]
    fn a_chunk_grows_by_a_bounded_factor_and_respects_the_engine_bounds() {
        let s = Sizing::cpu(2);
        assert_eq!(s.next(1000, None), 16);
        assert_eq!(s.next(1000, Some((16, 1e-9))), 16 * 16);
        assert_eq!(s.next(10_000_000, Some((1 << 20, 1e-9))), 1 << 17);
        assert_eq!(
            s.next(100, Some((16, 1e9))),
            2,
            "never below the thread count"
        );
        assert_eq!(
            s.next(100_000_000, Some((16, 1e9))),
            100_000_000usize.div_ceil(MAX_CHUNKS),
            "the count bound beats the time target"
        );
    }

    #[test]
    fn fixed_chunks_are_aligned_and_fill_only_the_gaps() {
        let gaps = vec![2..4, 6..11];
        let chunks = plan_all(
            Planner::new(Some(2), Sizing::cpu(2), 11, gaps.clone(), 0),
            1.0,
        );
        assert_eq!(chunks, vec![(1, 2..4), (3, 6..8), (4, 8..10), (5, 10..11)]);
        covers(&chunks, &gaps);
        // Sized by work: gaps are filled from the next free number on.
        let chunks = plan_all(Planner::new(None, Sizing::cpu(2), 11, gaps.clone(), 7), 1.0);
        covers(&chunks, &gaps);
        assert_eq!(chunks[0].0, 7);
    }
}
