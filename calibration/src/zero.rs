//! Re-zeroing: with every motor stopped, the sensor's reading is its zero error (an ACS712's
//! output offset drifts with temperature, −0.26 mV/°C for the 05B), so the offset alone is
//! moved to put that reading at 0 A; the gain and any higher terms are kept.

use std::time::Duration;

use rig_daq::calibration::Calibration;
use rig_daq::config::{CurrentSensor, RigConfig};
use rig_daq::daemon::{RecordOptions, Rig, TickLoop, TickOutcome};

use crate::sweep::{mean_std, SweepError};

/// One wheel's zero, measured with the motors stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Zero {
    /// The wheel.
    pub wheel: u32,
    /// The sensor's datasheet current at zero, A (the mean).
    pub x_a: f64,
    /// Standard deviation of the samples, A.
    pub std_a: f64,
    /// Samples.
    pub samples: u32,
}

impl Zero {
    /// `calibration` with its offset moved so that this zero reads 0 A.
    pub fn apply_to(&self, calibration: Calibration) -> Option<Calibration> {
        let mut c = calibration.coefficients().to_vec();
        c[0] -= calibration.apply(self.x_a);
        Calibration::polynomial(&c)
    }
}

/// The wheels of `config` whose sensor is an ACS712 (on an ADS1115 or a module's own ADC).
pub fn hall_wheels(config: &RigConfig) -> Vec<u32> {
    config
        .wheels
        .iter()
        .filter(|w| {
            matches!(
                w.current,
                CurrentSensor::Acs712 { .. } | CurrentSensor::Module { .. }
            )
        })
        .map(|w| w.n)
        .collect()
}

/// Capture `samples` samples of each of `wheels` with every motor stopped, on `rig` (opened
/// from `crate::sweep::uncalibrated(config)`), after `settle` for currents to die away.
pub fn measure(
    config: &RigConfig,
    rig: Rig,
    mut record: RecordOptions,
    wheels: &[u32],
    samples: u32,
    settle: Duration,
) -> Result<Vec<Zero>, SweepError> {
    let positions: Vec<usize> = wheels
        .iter()
        .map(|&w| crate::sweep::position_of(config, w))
        .collect::<Result<_, _>>()?;
    if rig.clock.is_virtual() && record.duration.is_none() {
        record.duration = Some(Duration::from_secs(3600));
    }
    let settle_ticks = (settle.as_secs_f64() / config.period.as_secs_f64()).ceil() as u64;
    let mut run = TickLoop::open(config, rig, record)?;
    let mut xs: Vec<Vec<f64>> = vec![Vec::new(); positions.len()];
    let mut last: Vec<Option<u64>> = vec![None; positions.len()];
    let mut ticks = 0u64;
    let limit = settle_ticks + u64::from(samples) * 4 + 400;
    let result = loop {
        if let TickOutcome::Stopped(cause) = run.tick(&mut StopAll) {
            break Err(SweepError::Stopped {
                point: 1,
                of: 1,
                cause,
            });
        }
        ticks += 1;
        if ticks <= settle_ticks {
            continue;
        }
        for (k, &p) in positions.iter().enumerate() {
            if let Some(s) = run.latest()[p].filter(|s| last[k] != Some(s.tick)) {
                last[k] = Some(s.tick);
                if xs[k].len() < samples as usize {
                    xs[k].push(s.value);
                }
            }
        }
        if xs.iter().all(|x| x.len() >= samples as usize) {
            break Ok(());
        }
        if ticks > limit {
            let k = xs
                .iter()
                .position(|x| x.len() < samples as usize)
                .unwrap_or(0);
            break Err(SweepError::Silent {
                wheel: wheels[k],
                ticks,
            });
        }
    };
    let finished = run.finish();
    result?;
    finished?;
    Ok(wheels
        .iter()
        .zip(&xs)
        .map(|(&wheel, x)| {
            let (x_a, std_a) = mean_std(x);
            Zero {
                wheel,
                x_a,
                std_a,
                samples: x.len() as u32,
            }
        })
        .collect())
}

/// A commander that stops every wheel, never finishing.
struct StopAll;

impl rig_daq::command::Commander for StopAll {
    fn command(
        &mut self,
        _tick: &rig_daq::command::TickContext,
        out: &mut [rig_daq::command::WheelCommand],
        _extra: &mut Vec<rig_daq::sample::Sample>,
    ) {
        out.fill(rig_daq::command::WheelCommand::Stop);
    }
}

/// The first line of a re-zeroed file (written once, however often the file is re-zeroed).
const REZEROED: &str =
    "# Re-zeroed by `rig calibrate --zero` (offset only; gain and points as calibrated).";

/// A calibration file's text with its offset (`coefficients[0]`) replaced by `offset_a` and
/// `zeroed` set to `date`; everything else, comments and layout included, as it was.
pub fn rezero_text(text: &str, offset_a: f64, date: &str) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e: toml_edit::TomlError| e.to_string())?;
    let Some(c) = doc.get_mut("coefficients").and_then(|c| c.as_array_mut()) else {
        return Err("the file has no `coefficients` array".into());
    };
    if c.is_empty() {
        return Err("`coefficients` is empty".into());
    }
    let old = c.get(0).map(|v| v.decor().clone());
    c.replace(0, (offset_a * 1e7).round() / 1e7);
    // Keep the spacing around the replaced number (`[ 0.012, …` stays `[ -0.05, …`).
    if let (Some(decor), Some(v)) = (old, c.get_mut(0)) {
        *v.decor_mut() = decor;
    }
    let date: toml_edit::Datetime = date.parse().map_err(|e| format!("{e}"))?;
    match doc.get_mut("zeroed").and_then(|z| z.as_value_mut()) {
        // In place, so a comment beside it stays.
        Some(z) => {
            let decor = z.decor().clone();
            *z = toml_edit::Value::from(date);
            *z.decor_mut() = decor;
        }
        None => doc["zeroed"] = toml_edit::value(date),
    }
    let body = doc.to_string();
    if body.starts_with(REZEROED) {
        Ok(body)
    } else {
        Ok(format!("{REZEROED}\n{body}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_moves_only_the_offset() {
        let c = Calibration::polynomial(&[-0.1, 0.98, 0.01]).unwrap();
        let z = Zero {
            wheel: 1,
            x_a: 0.08,
            std_a: 0.01,
            samples: 100,
        };
        let n = z.apply_to(c).unwrap();
        assert!(n.apply(0.08).abs() < 1e-12);
        assert_eq!(&n.coefficients()[1..], &c.coefficients()[1..]);
    }

    #[test]
    fn a_rezeroed_file_still_reads() {
        let text = "format = 1\nsensor = \"w1\"\ncoefficients = [0.012, 0.987]\n";
        let out = rezero_text(text, -0.05, "2026-12-16T20:00:00Z").unwrap();
        let f =
            rig_daq::calibration::CalibrationFile::parse(&out, std::path::Path::new("w")).unwrap();
        assert_eq!(f.calibration.coefficients(), [-0.05, 0.987]);
        assert_eq!(f.zeroed.as_deref(), Some("2026-12-16T20:00:00Z"));
    }

    #[test]
    fn a_rezeroed_file_keeps_its_comments_and_is_marked_once() {
        let text = "# wheel 1, bench of 2026-12-01\nformat = 1\nsensor = \"w1\"\n\
                    # offset, gain (A per A)\ncoefficients = [0.012, 0.987] # fitted by rig\n";
        let once = rezero_text(text, -0.05, "2026-12-16T20:00:00Z").unwrap();
        for kept in [
            "# wheel 1, bench of 2026-12-01",
            "# offset, gain (A per A)",
            "# fitted by rig",
            "sensor = \"w1\"",
        ] {
            assert!(once.contains(kept), "{kept:?} lost:\n{once}");
        }
        assert!(once.contains("coefficients = [-0.05, 0.987]"), "{once}");
        let twice = rezero_text(&once, -0.04, "2026-12-17T08:00:00Z").unwrap();
        assert_eq!(twice.matches(REZEROED).count(), 1, "{twice}");
        assert_eq!(twice.matches("zeroed =").count(), 1, "{twice}");
        let f = rig_daq::calibration::CalibrationFile::parse(&twice, std::path::Path::new("w"))
            .unwrap();
        assert_eq!(f.calibration.coefficients(), [-0.04, 0.987]);
        assert_eq!(f.zeroed.as_deref(), Some("2026-12-17T08:00:00Z"));
    }
}
