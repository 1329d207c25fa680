//! One durable run of a study (or shard) in an [`OutputDir`]: the engine chosen, a session
//! recorded in the journal, the missing chunks computed on a worker thread and journalled as they
//! finish, a GPU failure turned into a stop or a CPU fallback, then the final write phase
//! (results.csv, points.csv, plots, manifest.json; their sums in the journal). Interruption is
//! asked through a signal number (0: go on), so a stop drops only the chunk in flight, or ends the
//! write phase between two complete files. What is printed, and how a signal is caught, is the
//! caller's (`cli::study`).

use crate::engine::gpu::Precision;
use crate::output::results::ResultRow;
use crate::study::compute::chunking::Planner;
use crate::study::compute::run::{
    choose_engine, chunk_sizing, spawn_worker, Engine, EngineInfo, WorkPlan, WorkerEvent,
};
use crate::study::definition::shard::ShardSpec;
use crate::study::dir::{ensure_chunk_dir, start_directory, OutputDir};
use crate::study::error::RunError;
use crate::study::finish::write_outputs;
use crate::study::record::journal::{Journal, Session};
use crate::study::record::manifest::RunRecord;
use crate::study::Refusal;
use crate::study::{Backend, Study};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A run ready to execute: the directory held, the engine chosen, this session in the journal.
pub struct Run {
    pub study: Study,
    pub shard: Option<ShardSpec>,
    pub info: EngineInfo,
    pub journal: Journal,
    dir: OutputDir,
    engine: Engine,
    session: usize,
}

/// What happens while a run executes, for the caller to show.
pub enum Event {
    /// The GPU failed under `backend = "auto"`; this chunk and the rest run on the CPU, in
    /// `precision`.
    FellBack {
        chunk: usize,
        reason: String,
        precision: Precision,
    },
    /// Every chunk is computed; the final write phase starts.
    Computed,
}

/// Where a stop landed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// Between chunks: what finished is saved, the chunk in flight was dropped.
    Computing,
    /// In the write phase: every file on disk is complete, the journal has no `results`.
    Writing,
    /// After the outputs and the journal were written: the study is complete.
    Written,
}

/// How an executed run ended.
pub enum Outcome {
    /// Stopped by `signal` (its number) at `at`; `done` of `total` instances are saved.
    Interrupted {
        signal: usize,
        at: Stopped,
        done: usize,
        total: usize,
    },
    /// Complete: the files written (relative to the directory), rows per status, compute time.
    Finished {
        files: Vec<String>,
        status_counts: BTreeMap<String, usize>,
        instances: usize,
        wall_time_s: f64,
    },
}

impl Run {
    /// Choose the engine for the study's backend and precision, continue the directory's journal
    /// (keeping its chunking) or start a fresh one (chunks of `chunk_size`, or sized by work),
    /// and record this session. `note` gets a line when an asked chunk size is not used.
    pub fn new(
        study: Study,
        dir: OutputDir,
        shard: Option<ShardSpec>,
        chunk: Option<usize>,
        note: &mut dyn FnMut(&str),
    ) -> Result<Run, Refusal> {
        let (engine, fallback) = choose_engine(&study)?;
        let info = engine.info(study.precision, fallback);
        let mut dir = dir;
        let mut journal = match dir.journal.take() {
            Some(j) => {
                ensure_chunk_dir(&dir.path).map_err(|e| {
                    Refusal(format!(
                        "`--out`: cannot write into {}: {e}",
                        dir.path.display()
                    ))
                })?;
                if chunk.is_some() && chunk != j.chunk_size {
                    note(&format!(
                        "note: keeping the journal's chunks ({}; a resumed study keeps its chunks)",
                        match j.chunk_size {
                            Some(c) => format!("{c} instances each"),
                            None => "sized by work".to_string(),
                        }
                    ));
                }
                j
            }
            None => {
                let len = study.len();
                let count = shard.map_or(len, |s| s.count(len));
                let mut j = Journal::new(&study, shard, count, chunk);
                start_directory(&dir.path, &mut j)?;
                j
            }
        };
        journal.push_session(Session {
            started_unix_s: unix_now(),
            engine: info.clone(),
        });
        let session = journal.sessions.len() - 1;
        Ok(Run {
            study,
            shard,
            info,
            journal,
            dir,
            engine,
            session,
        })
    }

    /// The directory the run writes into.
    pub fn path(&self) -> &std::path::Path {
        &self.dir.path
    }

    /// Instances still to compute.
    pub fn left(&self) -> usize {
        self.journal.missing_ranges().iter().map(|r| r.len()).sum()
    }

    /// Compute the missing chunks, then write the outputs. `signal` non-zero stops the run (the
    /// worker starts no new chunk; the write phase stops before its next file); `progress` gets
    /// integration steps as they are done; `on_event` what the caller may want to show.
    pub fn execute(
        self,
        signal: Arc<AtomicUsize>,
        progress: Arc<dyn Fn(u64) + Send + Sync>,
        on_event: &mut dyn FnMut(Event),
    ) -> Result<Outcome, RunError> {
        let Run {
            study,
            shard,
            info,
            mut journal,
            dir,
            engine,
            mut session,
        } = self;
        let out = dir.path.clone();
        let saved = |j: &Journal| (j.instances_done(), j.instances);
        let adapter = match &engine {
            Engine::Gpu(g) => Some(g.adapter_info()),
            Engine::Cpu(_) => None,
        };
        let missing = journal.missing_ranges();
        if !missing.is_empty() {
            let plan = WorkPlan {
                planner: Planner::new(
                    journal.chunk_size,
                    chunk_sizing(&engine),
                    journal.instances,
                    missing,
                    journal.next_chunk_number(&out),
                ),
                shard,
            };
            let events = spawn_worker(
                study.clone(),
                engine,
                study.precision,
                study.backend == Backend::Auto,
                plan,
                progress,
                signal.clone(),
            );
            let mut handle = |ev: WorkerEvent,
                              journal: &mut Journal,
                              on_event: &mut dyn FnMut(Event)|
             -> Result<(), RunError> {
                match ev {
                    WorkerEvent::Done {
                        chunk,
                        first,
                        instances,
                        stats,
                        wall_s,
                    } => {
                        let rows: Vec<ResultRow> = instances
                            .iter()
                            .zip(&stats)
                            .map(|(i, s)| study.result_row(i, s))
                            .collect();
                        journal
                            .record_chunk(&out, chunk, first, &rows, session, wall_s)
                            .map_err(|error| {
                                let (done, total) = saved(journal);
                                RunError::Write { error, done, total }
                            })
                    }
                    WorkerEvent::FellBack {
                        chunk,
                        reason,
                        engine,
                    } => {
                        on_event(Event::FellBack {
                            chunk,
                            reason,
                            precision: engine.precision,
                        });
                        session = journal.push_session(Session {
                            started_unix_s: unix_now(),
                            engine,
                        });
                        Ok(())
                    }
                    WorkerEvent::GpuFailed { chunk, error } => {
                        let (done, total) = saved(journal);
                        Err(RunError::Gpu {
                            chunk,
                            error,
                            done,
                            total,
                        })
                    }
                }
            };
            loop {
                // The worker also stops on a signal, so a closed channel is checked for one too.
                let worker_done = match events.recv_timeout(Duration::from_millis(100)) {
                    Ok(ev) => {
                        handle(ev, &mut journal, on_event)?;
                        false
                    }
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => false,
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => true,
                };
                let sig = signal.load(Ordering::SeqCst);
                if sig != 0 {
                    // Keep what already finished; only the chunk being computed is dropped (the
                    // worker starts no new one once `signal` is set).
                    while let Ok(ev) = events.try_recv() {
                        handle(ev, &mut journal, on_event)?;
                    }
                    let (done, total) = saved(&journal);
                    return Ok(Outcome::Interrupted {
                        signal: sig,
                        at: Stopped::Computing,
                        done,
                        total,
                    });
                }
                if worker_done {
                    break;
                }
            }
            on_event(Event::Computed);
            if !journal.all_chunks_done() {
                return Err(RunError::WorkerStopped);
            }
        }

        let wall = journal.wall_s();
        let record = RunRecord {
            engine: info,
            wall_time_s: wall,
            shard,
            sessions: journal.sessions.clone(),
            shards: Vec::new(),
            adapter,
        };
        // A signal during the final write phase stops it between two files (each written
        // atomically) and leaves the journal without `results`: a resume writes the outputs
        // again from the chunks.
        let stopped = || signal.load(Ordering::SeqCst) != 0;
        let written = {
            let j = &journal;
            let out = &out;
            let mut rows = |sink: &mut dyn FnMut(Vec<ResultRow>) -> anyhow::Result<()>| {
                j.for_each_chunk(out, &mut |_, rows| sink(rows))
            };
            write_outputs(out, &study, &mut rows, record, &stopped)
        };
        let (done, total) = saved(&journal);
        let sig = signal.load(Ordering::SeqCst);
        if sig != 0 {
            return Ok(Outcome::Interrupted {
                signal: sig,
                at: Stopped::Writing,
                done,
                total,
            });
        }
        let crate::study::finish::Written {
            files,
            results,
            outputs,
            status_counts,
        } = written.map_err(|error| RunError::Write { error, done, total })?;
        journal.results = Some(results);
        journal.outputs = outputs;
        journal
            .save(&out)
            .map_err(|error| RunError::Write { error, done, total })?;
        let sig = signal.load(Ordering::SeqCst);
        if sig != 0 {
            return Ok(Outcome::Interrupted {
                signal: sig,
                at: Stopped::Written,
                done,
                total,
            });
        }
        Ok(Outcome::Finished {
            files,
            status_counts,
            instances: journal.instances,
            wall_time_s: wall,
        })
    }
}

fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
