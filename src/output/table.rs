//! Any of vibromap's CSV tables (results, points, designs) read back by column name, and sliced
//! for a figure: rows kept by `KEY=VALUE` conditions, the distinct values of a column, one series
//! per combination of the remaining grouping columns. Knows nothing of studies: the caller says
//! which columns are the table's axes.

use std::path::{Path, PathBuf};

/// Why a CSV table cannot be read back, serialised or sliced. A reading error names the file (or
/// what the caller calls the source) and the row, and prints the `csv` error after it: the words
/// the user has read since these were error contexts.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("cannot read {}: {err}", path.display())]
    Open { path: PathBuf, err: csv::Error },
    #[error("{what}: the header is unreadable: {err}")]
    Header { what: String, err: csv::Error },
    /// `row` counts from 1, the header not included.
    #[error("{what}: row {row} is malformed: {err}")]
    Row {
        what: String,
        row: usize,
        err: csv::Error,
    },
    #[error(
        "{what}: row {row} is malformed: the design column `{key}` holds {text:?}, not a number"
    )]
    DesignValue {
        what: String,
        row: usize,
        key: String,
        text: String,
    },
    /// `columns` lists the table's columns, each in backticks.
    #[error("no column `{key}`; the table has {columns}")]
    NoColumn { key: String, columns: String },
    /// A condition no row meets; `values` are (up to 12 of) the column's values there.
    #[error("`{key}={value}` matches no row{}; `{key}` has {values}", if *.with_others { " (with the other conditions)" } else { "" })]
    NoMatch {
        key: String,
        value: f64,
        with_others: bool,
        values: String,
    },
    #[error("`{0}`: a condition is KEY=VALUE, e.g. feed_mass=20")]
    NotACondition(String),
    #[error("`{text}`: the value of `{key}` must be a finite number")]
    ConditionValue { text: String, key: String },
    /// Serialising rows (into memory, so in practice a row serde cannot write).
    #[error(transparent)]
    Csv(#[from] csv::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A design column spliced into a table that has no column to put it after.
    #[error("the table has no `{0}` column")]
    NoAnchor(String),
    #[error("a row has {got} design values for {want} design columns")]
    DesignCount { got: usize, want: usize },
}

/// A CSV table held as text, by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub headers: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// One `KEY=VALUE` condition of `--where`.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    pub key: String,
    pub value: f64,
}

impl std::str::FromStr for Condition {
    type Err = TableError;

    fn from_str(s: &str) -> Result<Condition, TableError> {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| TableError::NotACondition(s.to_string()))?;
        // No row holds an infinite or NaN axis value, and `inf` would pass the closeness test
        // of every finite one: refused like text.
        let value: f64 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| TableError::ConditionValue {
                text: s.to_string(),
                key: key.trim().to_string(),
            })?;
        Ok(Condition {
            key: key.trim().to_string(),
            value,
        })
    }
}

/// Values closer than this (relative) are the same axis value: a value typed on the command line
/// need not repeat every digit of one computed as `from + (to − from) i / (n − 1)`.
const SAME_VALUE: f64 = 1e-9;

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_finite() && b.is_finite() && (a - b).abs() <= SAME_VALUE * a.abs().max(b.abs()))
}

impl Table {
    pub fn read(path: &Path) -> Result<Table, TableError> {
        let mut r = csv::Reader::from_path(path).map_err(|err| TableError::Open {
            path: path.to_path_buf(),
            err,
        })?;
        let what = || path.display().to_string();
        let headers = r
            .headers()
            .map_err(|err| TableError::Header { what: what(), err })?
            .iter()
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for (i, rec) in r.records().enumerate() {
            let rec = rec.map_err(|err| TableError::Row {
                what: what(),
                row: i + 1,
                err,
            })?;
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(Table { headers, rows })
    }

    /// The index of column `key`, or an error listing the columns there are.
    pub fn column(&self, key: &str) -> Result<usize, TableError> {
        self.headers
            .iter()
            .position(|h| h == key)
            .ok_or_else(|| TableError::NoColumn {
                key: key.to_string(),
                columns: self
                    .headers
                    .iter()
                    .map(|h| format!("`{h}`"))
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The distinct texts of column `c` when none of its non-empty cells is a number (a text
    /// column such as `status`), else `None`.
    pub fn text_values(&self, c: usize) -> Option<Vec<String>> {
        let mut seen: Vec<String> = Vec::new();
        for row in &self.rows {
            let cell = row[c].trim();
            if cell.is_empty() {
                continue;
            }
            if cell.parse::<f64>().is_ok() {
                return None;
            }
            if !seen.iter().any(|s| s == cell) {
                seen.push(cell.to_string());
            }
        }
        (!seen.is_empty()).then_some(seen)
    }

    /// Row `r`'s value in column `c` as a number (NaN for an empty or non-numeric cell).
    pub fn number(&self, r: usize, c: usize) -> f64 {
        self.rows[r][c].parse().unwrap_or(f64::NAN)
    }

    /// The rows that meet every condition; an error names a condition no row meets, with the
    /// values its column has.
    pub fn select(&self, conditions: &[Condition]) -> Result<Vec<usize>, TableError> {
        let mut keep: Vec<usize> = (0..self.rows.len()).collect();
        for c in conditions {
            let col = self.column(&c.key)?;
            let next: Vec<usize> = keep
                .iter()
                .cloned()
                .filter(|&r| same(self.number(r, col), c.value))
                .collect();
            if next.is_empty() {
                let values = self.distinct(&keep, col);
                let shown: Vec<String> = values.iter().take(12).map(|v| v.to_string()).collect();
                return Err(TableError::NoMatch {
                    key: c.key.clone(),
                    value: c.value,
                    with_others: conditions.len() > 1,
                    values: shown.join(", ") + if values.len() > 12 { ", …" } else { "" },
                });
            }
            keep = next;
        }
        Ok(keep)
    }

    /// The distinct finite values of column `c` among `rows`, ascending.
    pub fn distinct(&self, rows: &[usize], c: usize) -> Vec<f64> {
        let mut v: Vec<f64> = rows
            .iter()
            .map(|&r| self.number(r, c))
            .filter(|x| x.is_finite())
            .collect();
        v.sort_by(f64::total_cmp);
        v.dedup_by(|a, b| same(*a, *b));
        v
    }

    /// `rows` grouped by their values in `by` (columns), in order of first appearance.
    pub fn groups(&self, rows: &[usize], by: &[usize]) -> Vec<(Vec<f64>, Vec<usize>)> {
        let mut out: Vec<(Vec<f64>, Vec<usize>)> = Vec::new();
        for &r in rows {
            let key: Vec<f64> = by.iter().map(|&c| self.number(r, c)).collect();
            match out.iter_mut().find(|(k, _)| {
                k.len() == key.len()
                    && k.iter()
                        .zip(&key)
                        .all(|(a, b)| same(*a, *b) || (a.is_nan() && b.is_nan()))
            }) {
                Some((_, g)) => g.push(r),
                None => out.push((key, vec![r])),
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        let rows = [
            ["133", "10", "0.3", "0.1"],
            ["138", "10", "0.3", "-0.2"],
            ["133", "20", "0.3", "0.12"],
            ["138", "20", "0.5", ""],
        ];
        Table {
            headers: ["omega_ss", "feed_mass", "feed.friction", "velocity_mean"]
                .map(String::from)
                .to_vec(),
            rows: rows.iter().map(|r| r.map(String::from).to_vec()).collect(),
        }
    }

    #[test]
    fn conditions_select_rows_and_name_what_is_there_when_none_match() {
        let t = table();
        let c: Condition = "feed_mass=20".parse().unwrap();
        assert_eq!(t.select(&[c]).unwrap(), vec![2, 3]);
        let near: Condition = "omega_ss=133.0000000001".parse().unwrap();
        assert_eq!(t.select(&[near]).unwrap(), vec![0, 2]);
        let e = t
            .select(&["feed_mass=30".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("`feed_mass` has 10, 20"), "{e}");
        let e = t
            .select(&["mass=30".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no column `mass`") && e.contains("`feed_mass`"),
            "{e}"
        );
        assert!("feed_mass".parse::<Condition>().is_err());
        assert!("feed_mass=heavy".parse::<Condition>().is_err());
        // Issue 20 item 5: `inf` passed the closeness test of every finite value and matched
        // every row; no row holds a non-finite axis value, so it is refused like text.
        for bad in ["feed_mass=inf", "feed_mass=-inf", "feed_mass=NaN"] {
            let e = bad.parse::<Condition>().unwrap_err().to_string();
            assert!(e.contains("must be a finite number"), "{bad}: {e}");
        }
        assert!(!same(20.0, f64::INFINITY) && !same(f64::INFINITY, 20.0));
    }

    #[test]
    fn groups_keep_first_appearance_and_empty_cells_are_nan() {
        let t = table();
        let g = t.groups(&[0, 1, 2, 3], &[1]);
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].0.clone(), g[0].1.clone()), (vec![10.0], vec![0, 1]));
        assert!(t.number(3, 3).is_nan());
        assert_eq!(t.distinct(&[0, 1, 2, 3], 0), vec![133.0, 138.0]);
    }
}
