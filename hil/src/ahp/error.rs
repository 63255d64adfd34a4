//! Why an AHP problem is refused, with the numbers and the place that explain it.

use std::path::PathBuf;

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
