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
use std::path::Path;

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

mod error;

pub use error::AhpError;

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
mod tests;
