//! The drive-module conformance suite: every rule of docs/protocol.md a module must keep, checked
//! over a live serial link, one named check at a time ("Checking a module: rig check-module").
//!
//! [`run`] takes a [`RawLink`] (a [`Link`] that can also write raw bytes, so the suite can send
//! bad CRCs, garbage and over-long runs) and returns a [`Report`]: one [`CheckResult`] per check
//! with its name, the spec section it tests and a [`Verdict`]. Checks are independent where the
//! protocol allows: each starts from a stopped module (a `STOP_ALL`, then a fence), and every wait
//! has a timeout, so a silent module fails its checks instead of hanging the suite.
//!
//! Time is judged from the module's own clock where it matters (`TIME_SYNC_REPLY` and `SAMPLE`
//! stamps), so a module simulated slower than real time is judged fairly; wall-clock limits are
//! only there to fail instead of waiting for ever. The suite never turns a motor: every
//! `COMMAND` it sends has value 0.
//!
//! ```no_run
//! use rig_drivers::link::{conformance, SerialLink};
//! let mut link = SerialLink::open("/dev/ttyACM0", 115_200).unwrap();
//! let report = conformance::run(&mut link, &conformance::Options::new(1));
//! print!("{}", report.table());
//! assert!(report.passed());
//! ```

mod checks;
mod session;

use std::time::Duration;

use serde::Serialize;

use super::error::Result;
use super::{Link, SerialLink};

pub use checks::CHECKS;

/// A [`Link`] that can also put raw bytes on the wire (serial), for the framing checks.
pub trait RawLink: Link {
    /// Write `bytes` as they are (no framing added).
    fn write_raw(&mut self, bytes: &[u8]) -> Result<()>;
}

impl RawLink for SerialLink {
    fn write_raw(&mut self, bytes: &[u8]) -> Result<()> {
        SerialLink::write_raw(self, bytes)
    }
}

/// How the suite runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// The module id under test (0…0x7E).
    pub module: u8,
    /// The wire's baud rate, for the wire time of a frame in the timing checks (a PTY ignores
    /// it, a mock paces itself to it).
    pub baud: u32,
    /// Longest wall-clock wait for any one expected frame: a module that says nothing for this
    /// long fails the check.
    pub frame_timeout: Duration,
    /// Longest stream the sequence-wrap check may run; a wrap further away than this is
    /// skipped with the time it would need.
    pub wrap_budget: Duration,
}

impl Options {
    /// Defaults for module `module`: 115 200 baud, 2 s per frame, 10 s for the wrap.
    pub fn new(module: u8) -> Self {
        Options {
            module,
            baud: 115_200,
            frame_timeout: Duration::from_secs(2),
            wrap_budget: Duration::from_secs(10),
        }
    }
}

/// The outcome of one check.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "verdict", rename_all = "lowercase")]
pub enum Verdict {
    /// The module kept the rule; `seen` says what showed it.
    Pass {
        /// What the module did.
        seen: String,
    },
    /// The module broke the rule.
    Fail {
        /// What the spec asks for.
        expected: String,
        /// What came back.
        got: String,
    },
    /// Not checked, and why (a capability the module lacks, a wrap too far away).
    Skip {
        /// Why.
        reason: String,
    },
}

/// One row of the report.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CheckResult {
    /// The check's name, e.g. `crc-bad`.
    pub name: &'static str,
    /// The docs/protocol.md section it tests.
    pub section: &'static str,
    /// What happened.
    #[serde(flatten)]
    pub verdict: Verdict,
    /// Wall time the check took, ms.
    pub elapsed_ms: u64,
}

/// Every check's result, in the suite's order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Report {
    /// The module id checked.
    pub module: u8,
    /// One per check.
    pub results: Vec<CheckResult>,
}

impl Report {
    /// True when no check failed (skips allowed).
    pub fn passed(&self) -> bool {
        self.failed().next().is_none()
    }

    /// The failed checks.
    pub fn failed(&self) -> impl Iterator<Item = &CheckResult> {
        self.results
            .iter()
            .filter(|r| matches!(r.verdict, Verdict::Fail { .. }))
    }

    /// The names of the failed checks, in order.
    pub fn failed_names(&self) -> Vec<&'static str> {
        self.failed().map(|r| r.name).collect()
    }

    /// How many checks passed, failed and were skipped.
    pub fn counts(&self) -> (usize, usize, usize) {
        let mut c = (0, 0, 0);
        for r in &self.results {
            match r.verdict {
                Verdict::Pass { .. } => c.0 += 1,
                Verdict::Fail { .. } => c.1 += 1,
                Verdict::Skip { .. } => c.2 += 1,
            }
        }
        c
    }

    /// The human table: one line per check (`PASS`/`FAIL`/`SKIP`, name, section, what was
    /// seen), a failed check's expectation and answer indented under it, and a summary line.
    pub fn table(&self) -> String {
        let name_w = self.results.iter().map(|r| r.name.len()).max().unwrap_or(4);
        let sec_w = self
            .results
            .iter()
            .map(|r| r.section.len())
            .max()
            .unwrap_or(7);
        let mut out = format!(
            "{:<4}  {:<name_w$}  {:<sec_w$}  detail\n",
            "", "check", "section"
        );
        for r in &self.results {
            let (tag, detail) = match &r.verdict {
                Verdict::Pass { seen } => ("PASS", seen.clone()),
                Verdict::Fail { .. } => ("FAIL", String::new()),
                Verdict::Skip { reason } => ("SKIP", reason.clone()),
            };
            out.push_str(&format!(
                "{tag:<4}  {:<name_w$}  {:<sec_w$}  {detail}",
                r.name, r.section
            ));
            out = out.trim_end().to_owned();
            out.push('\n');
            if let Verdict::Fail { expected, got } = &r.verdict {
                out.push_str(&format!("      expected: {expected}\n"));
                out.push_str(&format!("      got:      {got}\n"));
            }
        }
        let (p, f, s) = self.counts();
        out.push_str(&format!(
            "module {:#04x}: {p} passed, {f} failed, {s} skipped\n",
            self.module
        ));
        out
    }
}

/// Run every check of [`CHECKS`] against module `options.module` on `link`, in order, on the
/// monotonic clock.
pub fn run<L: RawLink>(link: &mut L, options: &Options) -> Report {
    run_on(link, options, rig_clock::Clock::monotonic())
}

/// [`run`] on `clock`: the link's own (a virtual clock for an in-process mock module).
pub fn run_on<L: RawLink>(link: &mut L, options: &Options, clock: rig_clock::Clock) -> Report {
    let mut s = session::Session::new(link, options.clone(), clock.clone());
    let mut results = Vec::with_capacity(CHECKS.len());
    for check in CHECKS {
        let start = clock.now();
        let verdict = match s.reset().and_then(|()| (check.run)(&mut s)) {
            Ok(v) => v,
            Err(f) => Verdict::Fail {
                expected: f.expected,
                got: f.got,
            },
        };
        results.push(CheckResult {
            name: check.name,
            section: check.section,
            verdict,
            elapsed_ms: u64::try_from((clock.now() - start).as_millis()).unwrap_or(u64::MAX),
        });
    }
    // Leave the module as found: stopped.
    let _ = s.reset();
    Report {
        module: options.module,
        results,
    }
}

#[cfg(test)]
mod tests;
