//! Analytic hierarchy process (Saaty), to rank robot configurations over several criteria, as
//! the source research chose its configuration.
//!
//! - Criteria are weighed by a pairwise comparison matrix on Saaty's 1–9 scale: entry `(i, j)`
//!   says how much more important criterion `i` is than `j`; entries below the diagonal are the
//!   reciprocals of those above it, the diagonal is 1.
//! - Per criterion the alternatives are scored either by their own pairwise matrix, or by
//!   values: with [`Better::Higher`] the priorities are proportional to the values, with
//!   [`Better::Lower`] (energy: less is better) to their reciprocals, `1/E`, normalised to sum 1.
//! - A matrix's priorities are its principal eigenvector (power iteration to 1e-12), normalised
//!   to sum 1; with its eigenvalue λmax, the consistency index `CI = (λmax − n)/(n − 1)` and
//!   ratio `CR = CI/RI(n)` with Saaty's random indices ([`RANDOM_INDEX`]). Above
//!   [`CR_LIMIT`] the judgements are flagged inconsistent.
//! - The overall score of an alternative is `Σ criterion weight × its priority`.
//!
//! ```
//! use rig_hil::ahp::{priorities, PairwiseMatrix};
//! let m = PairwiseMatrix::new(vec![
//!     vec![1.0, 3.0, 5.0],
//!     vec![1.0 / 3.0, 1.0, 3.0],
//!     vec![1.0 / 5.0, 1.0 / 3.0, 1.0],
//! ], "criteria").unwrap();
//! let p = priorities(&m);
//! assert!((p.weights[0] - 0.637).abs() < 5e-4);
//! assert!(p.consistency.consistent);
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use toml::Spanned;

/// Saaty's random consistency index for n = 1..=10.
pub const RANDOM_INDEX: [f64; 10] = [0.0, 0.0, 0.58, 0.90, 1.12, 1.24, 1.32, 1.41, 1.45, 1.49];
/// Above this consistency ratio the judgements are flagged inconsistent.
pub const CR_LIMIT: f64 = 0.1;
/// The largest matrix with a random index.
pub const MAX_SIZE: usize = RANDOM_INDEX.len();
/// `a_ij·a_ji` may differ from 1 by this much, so that `0.333` stands for `1/3`.
pub const RECIPROCAL_TOLERANCE: f64 = 0.02;

/// Why an AHP problem is refused.
#[derive(Debug, thiserror::Error)]
pub enum AhpError {
    /// A file could not be read.
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the layout.
    #[error("{origin}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        origin: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A value in the file is refused; where it is and why.
    #[error("{origin}:{line}:{column}: {error}")]
    InFile {
        /// The file.
        origin: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        error: Box<AhpError>,
    },
    /// A judgement is neither a number nor a fraction `a/b`.
    #[error("judgement `{text}` is neither a number nor a fraction like 1/3")]
    BadJudgement {
        /// The text.
        text: String,
    },
    /// A matrix or list is empty.
    #[error("{what}: nothing to compare")]
    Empty {
        /// Which matrix.
        what: String,
    },
    /// A matrix is larger than the random index table.
    #[error("{what}: {n}×{n} is larger than {max}×{max}, the largest with a random index")]
    TooLarge {
        /// Which matrix.
        what: String,
        /// Its size.
        n: usize,
        /// The largest allowed.
        max: usize,
    },
    /// A row's length differs from the number of rows.
    #[error("{what}: row {row} has {len} entries, the matrix has {n} rows")]
    NotSquare {
        /// Which matrix.
        what: String,
        /// 1-based row.
        row: usize,
        /// Its length.
        len: usize,
        /// Number of rows.
        n: usize,
    },
    /// A judgement is outside Saaty's scale 1/9..9 (or not a positive number).
    #[error("{what}: entry ({row}, {column}) = {value} is outside Saaty's scale 1/9..9")]
    OutOfScale {
        /// Which matrix.
        what: String,
        /// 1-based row.
        row: usize,
        /// 1-based column.
        column: usize,
        /// The value.
        value: f64,
    },
    /// A diagonal entry is not 1.
    #[error("{what}: diagonal entry ({row}, {row}) = {value}; an item compared with itself is 1")]
    DiagonalNotOne {
        /// Which matrix.
        what: String,
        /// 1-based row.
        row: usize,
        /// The value.
        value: f64,
    },
    /// `a_ij · a_ji` is not 1.
    #[error("{what}: entry ({row}, {column}) = {value} but ({column}, {row}) = {mirror}; they must be reciprocals (product {product})")]
    NotReciprocal {
        /// Which matrix.
        what: String,
        /// 1-based row.
        row: usize,
        /// 1-based column.
        column: usize,
        /// `a_ij`.
        value: f64,
        /// `a_ji`.
        mirror: f64,
        /// Their product.
        product: f64,
    },
    /// A count differs from what it must match.
    #[error("{what}: {found} given, {expected} expected")]
    CountMismatch {
        /// What is counted.
        what: String,
        /// How many there are.
        found: usize,
        /// How many there must be.
        expected: usize,
    },
    /// A value score is not a positive number.
    #[error("{what}: value {index} = {value}; scores by value must be positive")]
    ValueNotPositive {
        /// Which criterion.
        what: String,
        /// 1-based index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A criterion has no scores.
    #[error("criterion `{criterion}` has no [scores.{criterion}]")]
    MissingScores {
        /// The criterion.
        criterion: String,
    },
    /// Scores for a criterion that does not exist.
    #[error("[scores.{name}]: no such criterion (criteria: {known:?})")]
    UnknownCriterion {
        /// The name given.
        name: String,
        /// The criteria.
        known: Vec<String>,
    },
    /// A criterion's scores give both or neither of `pairwise` and `values`.
    #[error("[scores.{criterion}]: give either `pairwise` or `values`, not {given}")]
    ScoreKind {
        /// The criterion.
        criterion: String,
        /// `both` or `neither`.
        given: &'static str,
    },
    /// An alternative in a by-name value list is missing or unknown.
    #[error("{what}: alternative `{name}` {problem}")]
    Alternative {
        /// Which criterion.
        what: String,
        /// The alternative.
        name: String,
        /// `has no value` or `is not an alternative`.
        problem: &'static str,
    },
    /// Two names are the same.
    #[error("{what}: `{name}` appears twice")]
    DuplicateName {
        /// Which list.
        what: String,
        /// The name.
        name: String,
    },
}

/// Result with [`AhpError`].
pub type Result<T> = std::result::Result<T, AhpError>;

/// A checked pairwise comparison matrix: square, at most [`MAX_SIZE`], entries on Saaty's
/// scale, diagonal 1, reciprocal within [`RECIPROCAL_TOLERANCE`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairwiseMatrix {
    values: DMatrix<f64>,
}

/// Where a matrix error points: (0-based row, column).
fn error_cell(err: &AhpError) -> Option<(usize, usize)> {
    match *err {
        AhpError::NotSquare { row, .. } => Some((row - 1, 0)),
        AhpError::OutOfScale { row, column, .. } | AhpError::NotReciprocal { row, column, .. } => {
            Some((row - 1, column - 1))
        }
        AhpError::DiagonalNotOne { row, .. } => Some((row - 1, row - 1)),
        _ => None,
    }
}

impl PairwiseMatrix {
    /// Check rows of judgements; `what` names the matrix in errors.
    pub fn new(rows: Vec<Vec<f64>>, what: &str) -> Result<Self> {
        let n = rows.len();
        let what = what.to_owned();
        if n == 0 {
            return Err(AhpError::Empty { what });
        }
        if n > MAX_SIZE {
            return Err(AhpError::TooLarge {
                what,
                n,
                max: MAX_SIZE,
            });
        }
        if let Some((row, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(AhpError::NotSquare {
                what,
                row: row + 1,
                len: r.len(),
                n,
            });
        }
        // The scale's ends with room for a rounded 1/9 such as 0.11.
        let (lo, hi) = (1.0 / 9.0 * (1.0 - RECIPROCAL_TOLERANCE), 9.0);
        for (i, r) in rows.iter().enumerate() {
            for (j, &v) in r.iter().enumerate() {
                if !(v.is_finite() && (lo..=hi).contains(&v)) {
                    return Err(AhpError::OutOfScale {
                        what,
                        row: i + 1,
                        column: j + 1,
                        value: v,
                    });
                }
            }
        }
        for (i, row) in rows.iter().enumerate() {
            if (row[i] - 1.0).abs() > 1e-9 {
                return Err(AhpError::DiagonalNotOne {
                    what,
                    row: i + 1,
                    value: row[i],
                });
            }
            for (j, below) in rows.iter().enumerate().skip(i + 1) {
                let product = row[j] * below[i];
                if (product - 1.0).abs() > RECIPROCAL_TOLERANCE {
                    return Err(AhpError::NotReciprocal {
                        what,
                        row: j + 1,
                        column: i + 1,
                        value: below[i],
                        mirror: row[j],
                        product,
                    });
                }
            }
        }
        Ok(Self {
            values: DMatrix::from_fn(n, n, |i, j| rows[i][j]),
        })
    }

    /// The matrix of a perfectly consistent judge: `a_ij = w_i / w_j` (weights positive, with
    /// ratios on the scale).
    pub fn from_weights(weights: &[f64], what: &str) -> Result<Self> {
        let rows = weights
            .iter()
            .map(|wi| weights.iter().map(|wj| wi / wj).collect())
            .collect();
        Self::new(rows, what)
    }

    /// Its size.
    pub fn len(&self) -> usize {
        self.values.nrows()
    }

    /// Whether it is empty (never, once checked).
    pub fn is_empty(&self) -> bool {
        self.values.nrows() == 0
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        self.values.get((i, j)).copied()
    }
}

/// How consistent a matrix's judgements are.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Consistency {
    /// Principal eigenvalue.
    pub lambda_max: f64,
    /// `CI = (λmax − n)/(n − 1)` (0 for n = 1).
    pub ci: f64,
    /// `CR = CI/RI(n)` (0 for n ≤ 2, where every matrix is consistent).
    pub cr: f64,
    /// `CR ≤ 0.1`.
    pub consistent: bool,
}

/// A matrix's priorities and consistency.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Priorities {
    /// Principal eigenvector, normalised to sum 1.
    pub weights: Vec<f64>,
    /// Its consistency.
    pub consistency: Consistency,
}

/// The principal eigenvector by power iteration (converges for positive matrices, which a
/// checked matrix is, by Perron–Frobenius), λmax, CI and CR.
pub fn priorities(matrix: &PairwiseMatrix) -> Priorities {
    let a = &matrix.values;
    let n = a.nrows();
    let mut w = DVector::from_element(n, 1.0 / n as f64);
    let mut lambda_max = n as f64;
    for _ in 0..100_000 {
        let v = a * &w;
        // With Σw = 1, Σ(Aw) → λmax as w → the eigenvector.
        lambda_max = v.sum();
        let v = v / lambda_max;
        let change = (&v - &w).amax();
        w = v;
        if change < 1e-12 {
            break;
        }
    }
    let ci = if n > 1 {
        (lambda_max - n as f64) / (n as f64 - 1.0)
    } else {
        0.0
    };
    let ri = RANDOM_INDEX[n - 1];
    let cr = if ri > 0.0 { ci / ri } else { 0.0 };
    Priorities {
        weights: w.iter().copied().collect(),
        consistency: Consistency {
            lambda_max,
            ci,
            cr,
            consistent: cr <= CR_LIMIT,
        },
    }
}

/// Which way a value score points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Better {
    /// More is better: priorities ∝ value.
    Higher,
    /// Less is better (energy, cost): priorities ∝ 1/value.
    Lower,
}

/// How the alternatives are scored on one criterion.
#[derive(Debug, Clone, PartialEq)]
pub enum Scores {
    /// By a pairwise matrix over the alternatives.
    Pairwise(PairwiseMatrix),
    /// By a positive value per alternative.
    Values {
        /// One per alternative, in order.
        values: Vec<f64>,
        /// Which way is better.
        better: Better,
    },
}

/// The criteria and their pairwise matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Criteria {
    /// Criterion names.
    pub names: Vec<String>,
    /// Pairwise importance, in the order of `names`.
    pub pairwise: PairwiseMatrix,
}

/// A whole AHP problem: alternatives, criteria, and per criterion the alternatives' scores.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Alternative names (configurations).
    pub alternatives: Vec<String>,
    /// The criteria.
    pub criteria: Criteria,
    /// Per criterion, in the order of the criteria's names.
    pub scores: Vec<Scores>,
}

/// One alternative's overall score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RankedAlternative {
    /// Its name.
    pub name: String,
    /// `Σ criterion weight × priority`.
    pub score: f64,
    /// 1 = best.
    pub rank: usize,
}

/// One criterion's weight and the consistency of its alternatives' matrix.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriterionWeight {
    /// Its name.
    pub name: String,
    /// Its weight (the criteria's priorities sum to 1).
    pub weight: f64,
    /// The alternatives' priorities on it, in the order of the alternatives.
    pub priorities: Vec<f64>,
    /// Consistency of the alternatives' pairwise matrix; `None` for scores by value.
    pub consistency: Option<Consistency>,
}

/// The result of an AHP problem.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Ranking {
    /// Best first.
    pub alternatives: Vec<RankedAlternative>,
    /// In the order given.
    pub criteria: Vec<CriterionWeight>,
    /// λmax of the criteria matrix.
    pub lambda_max: f64,
    /// CI of the criteria matrix.
    pub ci: f64,
    /// CR of the criteria matrix.
    pub cr: f64,
    /// Whether the criteria matrix and every alternatives' matrix have CR ≤ 0.1.
    pub consistent: bool,
}

fn check_unique(names: &[String], what: &str) -> Result<()> {
    for (k, name) in names.iter().enumerate() {
        if names[..k].contains(name) {
            return Err(AhpError::DuplicateName {
                what: what.to_owned(),
                name: name.clone(),
            });
        }
    }
    Ok(())
}

fn check_values(values: &[f64], expected: usize, what: &str) -> Result<()> {
    if values.len() != expected {
        return Err(AhpError::CountMismatch {
            what: format!("{what} values"),
            found: values.len(),
            expected,
        });
    }
    if let Some((index, &value)) = values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        return Err(AhpError::ValueNotPositive {
            what: what.to_owned(),
            index: index + 1,
            value,
        });
    }
    Ok(())
}

impl Problem {
    /// Check that the sizes agree: one score per criterion, each over every alternative.
    pub fn new(alternatives: Vec<String>, criteria: Criteria, scores: Vec<Scores>) -> Result<Self> {
        if alternatives.is_empty() {
            return Err(AhpError::Empty {
                what: "alternatives".into(),
            });
        }
        check_unique(&alternatives, "alternatives")?;
        check_unique(&criteria.names, "criteria")?;
        if criteria.names.len() != criteria.pairwise.len() {
            return Err(AhpError::CountMismatch {
                what: "criteria names for the criteria matrix".into(),
                found: criteria.names.len(),
                expected: criteria.pairwise.len(),
            });
        }
        if scores.len() != criteria.names.len() {
            return Err(AhpError::CountMismatch {
                what: "scores for the criteria".into(),
                found: scores.len(),
                expected: criteria.names.len(),
            });
        }
        for (name, s) in criteria.names.iter().zip(&scores) {
            match s {
                Scores::Pairwise(m) if m.len() != alternatives.len() => {
                    return Err(AhpError::CountMismatch {
                        what: format!("{name} matrix rows for the alternatives"),
                        found: m.len(),
                        expected: alternatives.len(),
                    })
                }
                Scores::Values { values, .. } => check_values(values, alternatives.len(), name)?,
                Scores::Pairwise(_) => {}
            }
        }
        Ok(Self {
            alternatives,
            criteria,
            scores,
        })
    }

    /// Read and check a problem file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| AhpError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parse and check TOML text; `origin` names it in errors, which point at `line:col` of
    /// the offending value. See `configs/ahp-example.toml` for the layout.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let raw: RawProblem = toml::from_str(text).map_err(|err| {
            let (line, column) = err
                .span()
                .map(|span| crate::params::line_column(text, span.start))
                .unwrap_or((0, 0));
            AhpError::Syntax {
                origin: origin.to_owned(),
                line,
                column,
                message: err.message().trim().to_owned(),
            }
        })?;
        let at = |offset: usize, error: AhpError| {
            let (line, column) = crate::params::line_column(text, offset);
            AhpError::InFile {
                origin: origin.to_owned(),
                line,
                column,
                error: Box::new(error),
            }
        };
        let criteria = Criteria {
            names: raw.criteria.names.clone(),
            pairwise: raw_matrix(&raw.criteria.pairwise, "criteria", &at)?,
        };
        let mut scores = Vec::with_capacity(criteria.names.len());
        for name in &criteria.names {
            let Some(s) = raw.scores.get_ref().get(name) else {
                return Err(at(
                    raw.scores.span().start,
                    AhpError::MissingScores {
                        criterion: name.clone(),
                    },
                ));
            };
            let what = format!("scores.{name}");
            let kind = |given| AhpError::ScoreKind {
                criterion: name.clone(),
                given,
            };
            scores.push(match (&s.get_ref().pairwise, &s.get_ref().values) {
                (Some(m), None) => Scores::Pairwise(raw_matrix(m, &what, &at)?),
                (None, Some(values)) => {
                    let plain: Vec<f64> = values.iter().map(|v| *v.get_ref()).collect();
                    check_values(&plain, raw.alternatives.len(), &what).map_err(|e| {
                        let offset = match &e {
                            AhpError::ValueNotPositive { index, .. } => {
                                values[index - 1].span().start
                            }
                            _ => s.span().start,
                        };
                        at(offset, e)
                    })?;
                    Scores::Values {
                        values: plain,
                        better: s.get_ref().better.unwrap_or(Better::Higher),
                    }
                }
                (Some(_), Some(_)) => return Err(at(s.span().start, kind("both"))),
                (None, None) => return Err(at(s.span().start, kind("neither"))),
            });
        }
        if let Some((name, s)) = raw
            .scores
            .get_ref()
            .iter()
            .find(|(name, _)| !criteria.names.contains(name))
        {
            return Err(at(
                s.span().start,
                AhpError::UnknownCriterion {
                    name: name.clone(),
                    known: criteria.names.clone(),
                },
            ));
        }
        Self::new(raw.alternatives, criteria, scores).map_err(|e| at(0, e))
    }

    /// Score `criterion` by values given per alternative name, e.g. measured energies with
    /// [`Better::Lower`]; every alternative must have one.
    pub fn set_values(
        &mut self,
        criterion: &str,
        values: &[(String, f64)],
        better: Better,
    ) -> Result<()> {
        let Some(k) = self.criteria.names.iter().position(|n| n == criterion) else {
            return Err(AhpError::UnknownCriterion {
                name: criterion.to_owned(),
                known: self.criteria.names.clone(),
            });
        };
        if let Some((name, _)) = values.iter().find(|(n, _)| !self.alternatives.contains(n)) {
            return Err(AhpError::Alternative {
                what: criterion.to_owned(),
                name: name.clone(),
                problem: "is not an alternative",
            });
        }
        let mut ordered = Vec::with_capacity(self.alternatives.len());
        for name in &self.alternatives {
            match values.iter().find(|(n, _)| n == name) {
                Some(&(_, v)) => ordered.push(v),
                None => {
                    return Err(AhpError::Alternative {
                        what: criterion.to_owned(),
                        name: name.clone(),
                        problem: "has no value",
                    })
                }
            }
        }
        check_values(&ordered, self.alternatives.len(), criterion)?;
        self.scores[k] = Scores::Values {
            values: ordered,
            better,
        };
        Ok(())
    }

    /// Weigh the criteria, score the alternatives and rank them.
    pub fn rank(&self) -> Ranking {
        let top = priorities(&self.criteria.pairwise);
        let mut consistent = top.consistency.consistent;
        let mut totals = vec![0.0; self.alternatives.len()];
        let mut criteria = Vec::with_capacity(self.scores.len());
        for ((name, &weight), s) in self
            .criteria
            .names
            .iter()
            .zip(&top.weights)
            .zip(&self.scores)
        {
            let (local, consistency) = match s {
                Scores::Pairwise(m) => {
                    let p = priorities(m);
                    (p.weights, Some(p.consistency))
                }
                Scores::Values { values, better } => (value_priorities(values, *better), None),
            };
            consistent &= consistency.is_none_or(|c| c.consistent);
            for (t, p) in totals.iter_mut().zip(&local) {
                *t += weight * p;
            }
            criteria.push(CriterionWeight {
                name: name.clone(),
                weight,
                priorities: local,
                consistency,
            });
        }
        let mut order: Vec<usize> = (0..totals.len()).collect();
        // Stable: ties keep the order given.
        order.sort_by(|&a, &b| totals[b].total_cmp(&totals[a]));
        Ranking {
            alternatives: order
                .iter()
                .enumerate()
                .map(|(rank, &k)| RankedAlternative {
                    name: self.alternatives[k].clone(),
                    score: totals[k],
                    rank: rank + 1,
                })
                .collect(),
            criteria,
            lambda_max: top.consistency.lambda_max,
            ci: top.consistency.ci,
            cr: top.consistency.cr,
            consistent,
        }
    }
}

/// Priorities from positive values: ∝ v (higher better) or ∝ 1/v (lower better), sum 1.
pub fn value_priorities(values: &[f64], better: Better) -> Vec<f64> {
    let raw: Vec<f64> = match better {
        Better::Higher => values.to_vec(),
        Better::Lower => values.iter().map(|v| 1.0 / v).collect(),
    };
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|v| v / sum).collect()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProblem {
    alternatives: Vec<String>,
    criteria: RawCriteria,
    scores: Spanned<BTreeMap<String, Spanned<RawScores>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCriteria {
    names: Vec<String>,
    pairwise: RawMatrix,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScores {
    pairwise: Option<RawMatrix>,
    values: Option<Vec<Spanned<f64>>>,
    better: Option<Better>,
}

type RawMatrix = Spanned<Vec<Spanned<Vec<Spanned<Judgement>>>>>;

/// A judgement as written: a number, or a fraction such as `"1/3"`.
#[derive(Deserialize)]
#[serde(untagged)]
enum Judgement {
    Number(f64),
    Text(String),
}

impl Judgement {
    fn value(&self) -> Result<f64> {
        let bad = |text: &str| AhpError::BadJudgement {
            text: text.to_owned(),
        };
        match self {
            Judgement::Number(v) => Ok(*v),
            Judgement::Text(text) => match text.split_once('/') {
                Some((a, b)) => {
                    let a: f64 = a.trim().parse().map_err(|_| bad(text))?;
                    let b: f64 = b.trim().parse().map_err(|_| bad(text))?;
                    Ok(a / b)
                }
                None => text.trim().parse().map_err(|_| bad(text)),
            },
        }
    }
}

/// Check a matrix from the file, pointing errors at the offending entry.
fn raw_matrix(
    raw: &RawMatrix,
    what: &str,
    at: &impl Fn(usize, AhpError) -> AhpError,
) -> Result<PairwiseMatrix> {
    let mut rows = Vec::with_capacity(raw.get_ref().len());
    for row in raw.get_ref() {
        let mut values = Vec::with_capacity(row.get_ref().len());
        for cell in row.get_ref() {
            values.push(
                cell.get_ref()
                    .value()
                    .map_err(|e| at(cell.span().start, e))?,
            );
        }
        rows.push(values);
    }
    PairwiseMatrix::new(rows, what).map_err(|e| {
        let offset = error_cell(&e)
            .and_then(|(i, j)| {
                let row = raw.get_ref().get(i)?;
                Some(
                    row.get_ref()
                        .get(j)
                        .map_or(row.span().start, |c| c.span().start),
                )
            })
            .unwrap_or(raw.span().start);
        at(offset, e)
    })
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;

    fn matrix(rows: &[&[f64]]) -> PairwiseMatrix {
        PairwiseMatrix::new(rows.iter().map(|r| r.to_vec()).collect(), "test").unwrap()
    }

    /// `A·w = λ·w` row by row: checks the eigenpair without trusting the iteration.
    fn assert_eigenpair(m: &PairwiseMatrix, p: &Priorities) {
        let n = m.len();
        for i in 0..n {
            let row: f64 = (0..n)
                .map(|j| m.get(i, j).unwrap_or(f64::NAN) * p.weights[j])
                .sum();
            assert_relative_eq!(
                row,
                p.consistency.lambda_max * p.weights[i],
                max_relative = 1e-10
            );
        }
        assert_relative_eq!(p.weights.iter().sum::<f64>(), 1.0, epsilon = 1e-12);
    }

    #[test]
    fn saaty_three_by_three() {
        // [[1,3,5],[1/3,1,3],[1/5,1/3,1]]: weights 0.637, 0.258, 0.105, λmax 3.039,
        // CI = 0.039/2 = 0.0193, CR = 0.0193/0.58 = 0.033 (cross-checked with numpy's eig:
        // 0.636986, 0.258285, 0.104729, λ 3.038511, CR 0.033199).
        let m = matrix(&[
            &[1.0, 3.0, 5.0],
            &[1.0 / 3.0, 1.0, 3.0],
            &[0.2, 1.0 / 3.0, 1.0],
        ]);
        let p = priorities(&m);
        assert_eigenpair(&m, &p);
        for (w, expected) in p.weights.iter().zip([0.636986, 0.258285, 0.104729]) {
            assert_relative_eq!(*w, expected, epsilon = 1e-6);
        }
        assert_relative_eq!(p.consistency.lambda_max, 3.038511, epsilon = 1e-6);
        assert_relative_eq!(p.consistency.ci, 0.019256, epsilon = 1e-6);
        assert_relative_eq!(p.consistency.cr, 0.033199, epsilon = 1e-6);
        assert!(p.consistency.consistent);
    }

    #[test]
    fn a_second_three_by_three() {
        // [[1,1/3,1/2],[3,1,3],[2,1/3,1]] (numpy: 0.157056, 0.593634, 0.249311, λ 3.053622,
        // CI 0.026811, CR 0.046225).
        let m = matrix(&[
            &[1.0, 1.0 / 3.0, 0.5],
            &[3.0, 1.0, 3.0],
            &[2.0, 1.0 / 3.0, 1.0],
        ]);
        let p = priorities(&m);
        assert_eigenpair(&m, &p);
        for (w, expected) in p.weights.iter().zip([0.157056, 0.593634, 0.249311]) {
            assert_relative_eq!(*w, expected, epsilon = 1e-6);
        }
        assert_relative_eq!(p.consistency.lambda_max, 3.053622, epsilon = 1e-6);
        assert_relative_eq!(p.consistency.cr, 0.046225, epsilon = 1e-6);
    }

    #[test]
    fn a_consistent_matrix_gives_its_weights_back() {
        // a_ij = w_i/w_j has eigenvector w with λ = n exactly: CI = CR = 0.
        let weights = [0.4, 0.3, 0.2, 0.1];
        let m = PairwiseMatrix::from_weights(&weights, "consistent").unwrap();
        let p = priorities(&m);
        for (w, expected) in p.weights.iter().zip(weights) {
            assert_relative_eq!(*w, expected, epsilon = 1e-12);
        }
        assert_relative_eq!(p.consistency.lambda_max, 4.0, epsilon = 1e-12);
        assert!(p.consistency.cr.abs() < 1e-12);
    }

    #[test]
    fn an_inconsistent_matrix_is_flagged() {
        // A beats B 9:1, B beats C 9:1, yet C beats A 9:1: by symmetry w = 1/3 each and
        // λ = 1 + 9 + 1/9 = 10.111, CI = 3.556, CR = 6.13.
        let m = matrix(&[
            &[1.0, 9.0, 1.0 / 9.0],
            &[1.0 / 9.0, 1.0, 9.0],
            &[9.0, 1.0 / 9.0, 1.0],
        ]);
        let p = priorities(&m);
        assert_relative_eq!(p.consistency.lambda_max, 10.0 + 1.0 / 9.0, epsilon = 1e-9);
        assert_relative_eq!(p.consistency.cr, 6.130268, epsilon = 1e-6);
        assert!(!p.consistency.consistent);
    }

    #[test]
    fn bad_matrices_are_refused() {
        let err = |rows: &[&[f64]]| {
            PairwiseMatrix::new(rows.iter().map(|r| r.to_vec()).collect(), "criteria")
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err(&[&[1.0, 3.0], &[3.0, 1.0]]),
            "criteria: entry (2, 1) = 3 but (1, 2) = 3; they must be reciprocals (product 9)"
        );
        assert_eq!(
            err(&[&[1.0, 12.0], &[1.0 / 12.0, 1.0]]),
            "criteria: entry (1, 2) = 12 is outside Saaty's scale 1/9..9"
        );
        assert_eq!(
            err(&[&[1.0, -2.0], &[-0.5, 1.0]]),
            "criteria: entry (1, 2) = -2 is outside Saaty's scale 1/9..9"
        );
        assert_eq!(
            err(&[&[2.0, 1.0], &[1.0, 1.0]]),
            "criteria: diagonal entry (1, 1) = 2; an item compared with itself is 1"
        );
        assert_eq!(
            err(&[&[1.0, 1.0], &[1.0]]),
            "criteria: row 2 has 1 entries, the matrix has 2 rows"
        );
        assert_eq!(err(&[]), "criteria: nothing to compare");
        // Rounded reciprocals pass: 0.333 for 1/3.
        matrix(&[&[1.0, 3.0], &[0.333, 1.0]]);
    }

    fn example() -> Problem {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/ahp-example.toml");
        Problem::from_file(&path).unwrap()
    }

    #[test]
    fn the_example_file_ranks_the_five_configurations() {
        // Expected figures from numpy's eig on the same file (priorities ∝ 1/E for energy).
        let ranking = example().rank();
        let weights: Vec<f64> = ranking.criteria.iter().map(|c| c.weight).collect();
        for (w, expected) in weights.iter().zip([0.4030, 0.2444, 0.1367, 0.0791, 0.1367]) {
            assert_relative_eq!(*w, expected, epsilon = 1e-4);
        }
        assert_relative_eq!(ranking.cr, 0.0074, epsilon = 1e-4);
        assert!(ranking.consistent);
        let order: Vec<(&str, usize)> = ranking
            .alternatives
            .iter()
            .map(|a| (a.name.as_str(), a.rank))
            .collect();
        assert_eq!(
            order,
            [
                ("omni4", 1),
                ("mecanum4", 2),
                ("diff2", 3),
                ("omni3", 4),
                ("diff4", 5)
            ]
        );
        for (a, expected) in ranking
            .alternatives
            .iter()
            .zip([0.2388, 0.2023, 0.1929, 0.1898, 0.1763])
        {
            assert_relative_eq!(a.score, expected, epsilon = 1e-4);
        }
        let energy = &ranking.criteria[0];
        assert_eq!(energy.consistency, None);
        assert_relative_eq!(energy.priorities[0], 0.3028, epsilon = 1e-4);
        let json = serde_json::to_value(&ranking).unwrap();
        assert_eq!(json["alternatives"][0]["name"], "omni4");
        assert!(json["criteria"][1]["consistency"]["cr"].is_number());
    }

    #[test]
    fn measured_energies_replace_the_example_values() {
        // Lower is better: priorities ∝ 1/E. E = 10, 20, 20, 40, 40 J → 1/E sums to 0.25:
        // 0.4, 0.2, 0.2, 0.1, 0.1.
        let mut problem = example();
        let measured: Vec<(String, f64)> = [("diff2", 10.0), ("diff4", 20.0), ("omni3", 20.0)]
            .into_iter()
            .chain([("omni4", 40.0), ("mecanum4", 40.0)])
            .map(|(n, e)| (n.to_owned(), e))
            .collect();
        problem
            .set_values("energy", &measured, Better::Lower)
            .unwrap();
        let ranking = problem.rank();
        for (p, expected) in ranking.criteria[0]
            .priorities
            .iter()
            .zip([0.4, 0.2, 0.2, 0.1, 0.1])
        {
            assert_relative_eq!(*p, expected, epsilon = 1e-12);
        }
        let err = problem
            .set_values("energy", &measured[..4], Better::Lower)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "energy: alternative `mecanum4` has no value"
        );
        assert!(problem
            .set_values("speed", &measured, Better::Lower)
            .is_err());
    }

    const SMALL: &str = r#"alternatives = ["a", "b"]
[criteria]
names = ["energy", "mobility"]
pairwise = [[1, 3], ["1/3", 1]]
[scores.energy]
better = "lower"
values = [1.0, 2.0]
[scores.mobility]
pairwise = [[1, 2], [0.5, 1]]
"#;

    #[test]
    fn toml_errors_point_at_the_value() {
        let origin = Path::new("ahp.toml");
        assert!(Problem::from_toml_str(SMALL, origin).is_ok());
        let err = |text: &str| {
            Problem::from_toml_str(text, origin)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err(&SMALL.replace("[0.5, 1]", "[0.5, 11]")),
            "ahp.toml:9:27: scores.mobility: entry (2, 2) = 11 is outside Saaty's scale 1/9..9"
        );
        assert_eq!(
            err(&SMALL.replace("[[1, 2], [0.5, 1]]", "[[1, 2], [2, 1]]")),
            "ahp.toml:9:22: scores.mobility: entry (2, 1) = 2 but (1, 2) = 2; they must be reciprocals (product 4)"
        );
        assert_eq!(
            err(&SMALL.replace("\"1/3\"", "\"one third\"")),
            "ahp.toml:4:22: judgement `one third` is neither a number nor a fraction like 1/3"
        );
        assert_eq!(
            err(&SMALL.replace("values = [1.0, 2.0]", "values = [1.0, -2.0]")),
            "ahp.toml:7:16: scores.energy: value 2 = -2; scores by value must be positive"
        );
        assert!(err(&SMALL.replace("[scores.mobility]", "[scores.speed]"))
            .contains("criterion `mobility` has no [scores.mobility]"));
        assert!(
            err(&SMALL.replace("pairwise = [[1, 3]", "pairwise = [[1 3]"))
                .starts_with("ahp.toml:4:")
        );
    }
}
