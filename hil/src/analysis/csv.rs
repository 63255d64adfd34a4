//! Current traces from a CSV file, e.g. one exported by hand from an oscilloscope, a logger or
//! MATLAB.
//!
//! The first row is the header. One time column: `time_s` or `time` (seconds) or `time_ms`
//! (milliseconds). One column per wheel: `wheel1`, `wheel2`, … or `wheel1_a` (amps), or
//! `wheel1_ma` (milliamps). Header names are matched without case and surrounding spaces;
//! other columns are ignored. An empty wheel cell leaves that wheel without a sample at that
//! time (the others keep theirs); the time must be there on every row and increase. Files may
//! differ in sample rate and start time: alignment resamples them.
//!
//! ```
//! use rig_hil::analysis::csv::read_csv_str;
//! let traces = read_csv_str("time_ms,wheel1_ma,wheel2\n0,100,0.2\n5,,0.3\n", "run.csv").unwrap();
//! assert_eq!(traces[0].0, "wheel1");
//! assert_eq!(traces[0].1.current_a, vec![0.1]);
//! assert_eq!(traces[1].1.time_s, vec![0.0, 0.005]);
//! ```

use std::path::Path;

use super::{AnalysisError, Result, Trace};

/// Read a CSV file of current traces; errors name the file, line and column.
pub fn read_csv(path: &Path) -> Result<Vec<(String, Trace)>> {
    // Bytes, not a string: a cell that is not UTF-8 is then the parser's error, which knows
    // its line and column, rather than an I/O error that knows neither.
    let bytes = std::fs::read(path).map_err(|source| AnalysisError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&bytes, &path.display().to_string())
}

/// A wheel column: its name, position and unit.
struct WheelColumn {
    number: usize,
    index: usize,
    /// Cell units per amp (1 or 1000); dividing keeps `100` mA exactly `0.1` A.
    per_a: f64,
    trace: Trace,
}

/// Parse CSV text of current traces; `origin` names it in errors. Traces come in column order,
/// named `wheel<N>`.
pub fn read_csv_str(text: &str, origin: &str) -> Result<Vec<(String, Trace)>> {
    parse(text.as_bytes(), origin)
}

fn parse(text: &[u8], origin: &str) -> Result<Vec<(String, Trace)>> {
    let mut reader = ::csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_reader(text);
    let mut records = reader.records();
    // The header row's own errors know no header names yet.
    let syntax = |err: ::csv::Error, headers: &[String]| {
        let column = match err.kind() {
            ::csv::ErrorKind::Utf8 { err, .. } => err.field() + 1,
            _ => 0,
        };
        AnalysisError::CsvSyntax {
            origin: origin.to_owned(),
            line: err.position().map_or(0, |p| p.line()),
            column,
            header: column.checked_sub(1).and_then(|i| headers.get(i)).cloned(),
            message: err.to_string(),
        }
    };
    let headers: Vec<String> = match records.next() {
        Some(row) => row
            .map_err(|e| syntax(e, &[]))?
            .iter()
            .map(str::to_owned)
            .collect(),
        None => Vec::new(),
    };
    let (time_index, time_per_s, mut wheels) = columns(&headers, origin)?;
    let mut previous_s: Option<f64> = None;
    for row in records {
        let row = row.map_err(|e| syntax(e, &headers))?;
        let line = row.position().map_or(0, |p| p.line());
        if row.len() != headers.len() {
            let column = row.len().min(headers.len());
            return Err(AnalysisError::CsvRowLength {
                origin: origin.to_owned(),
                line,
                column: column + 1,
                header: headers.get(column).cloned(),
                cell: row.get(column).map(str::to_owned),
                found: row.len(),
                expected: headers.len(),
            });
        }
        let number = |index: usize| -> Result<f64> {
            let cell = row.get(index).unwrap_or_default();
            match cell.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(AnalysisError::CsvNotNumeric {
                    origin: origin.to_owned(),
                    line,
                    column: index + 1,
                    header: headers[index].clone(),
                    cell: cell.to_owned(),
                }),
            }
        };
        let time_s = number(time_index)? / time_per_s;
        if let Some(previous_s) = previous_s.filter(|&p| time_s <= p) {
            return Err(AnalysisError::CsvTimeNotIncreasing {
                origin: origin.to_owned(),
                line,
                column: time_index + 1,
                header: headers[time_index].clone(),
                previous_s,
                time_s,
            });
        }
        previous_s = Some(time_s);
        for wheel in &mut wheels {
            if row.get(wheel.index).is_some_and(str::is_empty) {
                continue;
            }
            let current_a = number(wheel.index)? / wheel.per_a;
            wheel.trace.time_s.push(time_s);
            wheel.trace.current_a.push(current_a);
        }
    }
    Ok(wheels
        .into_iter()
        .map(|w| (format!("wheel{}", w.number), w.trace))
        .collect())
}

/// The time column (index, units per second) and the wheel columns of a header.
fn columns(headers: &[String], origin: &str) -> Result<(usize, f64, Vec<WheelColumn>)> {
    let duplicate = |index: usize, what: String, first: usize| AnalysisError::CsvDuplicateColumn {
        origin: origin.to_owned(),
        column: index + 1,
        header: headers[index].clone(),
        what,
        first_column: first + 1,
    };
    let mut time: Option<(usize, f64)> = None;
    let mut wheels: Vec<WheelColumn> = Vec::new();
    for (index, header) in headers.iter().enumerate() {
        // A spreadsheet's export may start with a byte-order mark; it is not part of the name.
        let name = header
            .trim_start_matches('\u{feff}')
            .trim()
            .to_ascii_lowercase();
        let time_per_s = match name.as_str() {
            "time_s" | "time" => Some(1.0),
            "time_ms" => Some(1e3),
            _ => None,
        };
        if let Some(per_s) = time_per_s {
            if let Some((first, _)) = time {
                return Err(duplicate(index, "the time".into(), first));
            }
            time = Some((index, per_s));
            continue;
        }
        let Some((number, per_a)) = wheel_column(&name) else {
            continue;
        };
        if let Some(first) = wheels.iter().find(|w| w.number == number) {
            return Err(duplicate(index, format!("wheel{number}"), first.index));
        }
        wheels.push(WheelColumn {
            number,
            index,
            per_a,
            trace: Trace::default(),
        });
    }
    let Some((time_index, time_per_s)) = time else {
        return Err(AnalysisError::CsvNoTimeColumn {
            origin: origin.to_owned(),
            headers: headers.to_vec(),
        });
    };
    if wheels.is_empty() {
        return Err(AnalysisError::CsvNoWheelColumn {
            origin: origin.to_owned(),
            headers: headers.to_vec(),
        });
    }
    Ok((time_index, time_per_s, wheels))
}

/// `wheel<N>`, `wheel<N>_a` or `wheel<N>_ma` → (N, units per amp).
pub(crate) fn wheel_column(name: &str) -> Option<(usize, f64)> {
    let rest = name.strip_prefix("wheel")?;
    let digits = rest.len() - rest.trim_start_matches(|c: char| c.is_ascii_digit()).len();
    let (number, unit) = rest.split_at(digits);
    let per_a = match unit {
        "" | "_a" => 1.0,
        "_ma" => 1e3,
        _ => return None,
    };
    Some((number.parse().ok()?, per_a))
}
