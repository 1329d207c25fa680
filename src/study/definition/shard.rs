//! Shards: which instances of a study a `--shard K/N` run owns.
//!
//! Instance `i` belongs to shard `i mod N + 1` (round-robin over the grid index). The grid runs
//! replica innermost and ω next, so every shard gets an even mix of frequencies, masses and
//! replicas: the shards cost the same to within one instance, with no cost model to keep right.

use crate::study::Refusal;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Shard `k` of `n` (1-based, as written on the command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    pub k: usize,
    pub n: usize,
}

impl ShardSpec {
    /// Whether grid index `index` belongs to this shard.
    pub fn owns(&self, index: usize) -> bool {
        index % self.n == self.k - 1
    }

    /// How many of the indices `0..len` this shard owns, without listing them.
    pub fn count(&self, len: usize) -> usize {
        if len < self.k {
            0
        } else {
            (len - self.k) / self.n + 1
        }
    }

    /// The grid index of this shard's `position`-th instance (the inverse of counting owned
    /// indices), so that a shard's instances are enumerated without listing the grid.
    pub fn index_of(&self, position: usize) -> usize {
        self.k - 1 + position * self.n
    }
}

impl fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

impl FromStr for ShardSpec {
    type Err = Refusal;

    fn from_str(s: &str) -> Result<Self, Refusal> {
        let bad = || format!("`--shard`: expected K/N with 1 <= K <= N (e.g. 2/8), got `{s}`");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        if n == 0 || k == 0 || k > n {
            return Err(Refusal(bad()));
        }
        Ok(ShardSpec { k, n })
    }
}

/// The instances of a study a directory computes, by position: position `p` is grid index `p`,
/// or for shard K/N the p-th index that shard owns.
pub fn grid_index(shard: Option<ShardSpec>, position: usize) -> usize {
    match shard {
        Some(s) => s.index_of(position),
        None => position,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_indices() {
        for n in 1..6 {
            let specs: Vec<ShardSpec> = (1..=n).map(|k| ShardSpec { k, n }).collect();
            for i in 0..50 {
                assert_eq!(specs.iter().filter(|s| s.owns(i)).count(), 1);
            }
            for s in &specs {
                for len in 0..30 {
                    assert_eq!(s.count(len), (0..len).filter(|&i| s.owns(i)).count());
                    let owned: Vec<usize> = (0..len).filter(|&i| s.owns(i)).collect();
                    let by_position: Vec<usize> =
                        (0..s.count(len)).map(|p| s.index_of(p)).collect();
                    assert_eq!(owned, by_position);
                }
            }
        }
    }

    #[test]
    fn shard_specs_parse_and_reject_nonsense() {
        assert_eq!(
            "2/8".parse::<ShardSpec>().unwrap(),
            ShardSpec { k: 2, n: 8 }
        );
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
            assert!(bad.parse::<ShardSpec>().is_err(), "{bad}");
        }
    }
}
