//! The file as written: serde types that keep each key's position, before any checking.

use serde::Deserialize;
use toml::Spanned;

/// A whole `rig.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFile {
    pub rig: Spanned<RawRig>,
    #[serde(default)]
    pub command: Option<Spanned<RawCommand>>,
    #[serde(default)]
    pub stream: Option<RawStream>,
    #[serde(default)]
    pub recording: Option<RawRecording>,
    #[serde(default)]
    pub module: Vec<Spanned<RawModule>>,
    #[serde(default)]
    pub ads1115: Vec<Spanned<RawAds1115>>,
    #[serde(default)]
    pub wheel: Vec<Spanned<RawWheel>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRig {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub configuration: Option<Spanned<String>>,
    pub period_ms: Spanned<f64>,
    pub supply_v: Spanned<f64>,
    #[serde(default)]
    pub output_dir: Option<String>,
    #[serde(default)]
    pub virtual_time: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCommand {
    pub profile: Spanned<String>,
    #[serde(default)]
    pub duty: Option<Spanned<f64>>,
    #[serde(default)]
    pub straight_s: Option<Spanned<f64>>,
    #[serde(default)]
    pub turn_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawStream {
    #[serde(default)]
    pub enabled: Option<bool>,
    #[serde(default)]
    pub socket: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRecording {
    #[serde(default)]
    pub rotate_mb: Option<Spanned<f64>>,
    #[serde(default)]
    pub rotate_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawModule {
    pub name: Spanned<String>,
    pub kind: Spanned<String>,
    pub id: Spanned<i64>,
    #[serde(default)]
    pub port: Option<Spanned<String>>,
    #[serde(default)]
    pub baud: Option<Spanned<i64>>,
    #[serde(default)]
    pub fast_sync_read: Option<Spanned<bool>>,
    #[serde(default)]
    pub interface: Option<Spanned<String>>,
    #[serde(default)]
    pub seed: Option<Spanned<i64>>,
    #[serde(default)]
    pub drop_rate: Option<Spanned<f64>>,
    #[serde(default)]
    pub corrupt_rate: Option<Spanned<f64>>,
    #[serde(default)]
    pub drift_ppm: Option<Spanned<f64>>,
    #[serde(default)]
    pub sensor_gain: Option<Spanned<f64>>,
    #[serde(default)]
    pub sensor_offset_a: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAds1115 {
    pub name: Spanned<String>,
    pub bus: Spanned<String>,
    pub address: Spanned<i64>,
    #[serde(default)]
    pub data_rate_sps: Option<Spanned<i64>>,
    #[serde(default)]
    pub full_scale_v: Option<Spanned<f64>>,
    #[serde(default)]
    pub mode: Option<Spanned<String>>,
    #[serde(default)]
    pub i2c_khz: Option<Spanned<i64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWheel {
    pub n: Spanned<i64>,
    #[serde(default)]
    pub module: Option<Spanned<String>>,
    pub current: Spanned<RawCurrent>,
    #[serde(default)]
    pub max_current_a: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCurrent {
    pub source: Spanned<String>,
    // acs712
    #[serde(default)]
    pub adc: Option<Spanned<String>>,
    #[serde(default)]
    pub input: Option<Spanned<String>>,
    #[serde(default)]
    pub variant: Option<Spanned<String>>,
    #[serde(default)]
    pub vcc_v: Option<Spanned<f64>>,
    #[serde(default)]
    pub zero_offset_v: Option<Spanned<f64>>,
    // ina219
    #[serde(default)]
    pub bus: Option<Spanned<String>>,
    #[serde(default)]
    pub address: Option<Spanned<i64>>,
    #[serde(default)]
    pub shunt_ohm: Option<Spanned<f64>>,
    #[serde(default)]
    pub max_current_a: Option<Spanned<f64>>,
    // module
    #[serde(default)]
    pub channel: Option<Spanned<i64>>,
    // every source
    #[serde(default)]
    pub gain: Option<Spanned<f64>>,
    #[serde(default)]
    pub offset_a: Option<Spanned<f64>>,
    #[serde(default)]
    pub calibration: Option<Spanned<String>>,
}
