//! The durable record of a study's output directory: `journal.json` and `journal.log`
//! (`journal`), the chunk files and the rebuild of a lost journal from them (`chunks`), the sums
//! every recorded file is checked against (`sums`), the directory's lock (`lock`), `merge.json`
//! (`merge_record`), `manifest.json`'s schema (`manifest`), and whether a directory holds a
//! finished, intact study (`verify`).

pub mod chunks;
pub mod journal;
pub mod lock;
pub mod manifest;
pub mod merge_record;
pub mod sums;
pub mod verify;
