//! From raw to checked: every semantic rule, each problem reported at the key that breaks it.

use std::collections::{HashMap, HashSet};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Duration;

use toml::Spanned;

use super::raw::{RawAds1115, RawCommand, RawFile, RawModule};
use super::{
    Ads1115Config, AdsMode, CommandProfile, Diagnostic, I2cBus, ModuleConfig, RigConfig,
    RobotConfiguration, StreamConfig, Transport,
};

/// ADS1115 data rates (config DR field 0…7).
pub(super) const ADS_RATES_SPS: [u16; 8] = [8, 16, 32, 64, 128, 250, 475, 860];
/// ADS1115 full-scale ranges (config PGA field 0…5).
pub(super) const ADS_FULL_SCALES_V: [f64; 6] = [6.144, 4.096, 2.048, 1.024, 0.512, 0.256];

pub(super) struct Ctx<'a> {
    pub(super) text: &'a str,
    dir: PathBuf,
    pub(super) diags: Vec<Diagnostic>,
    /// Names of the `[[module]]` tables that had an error of their own: a wheel naming one gets no
    /// knock-on "unknown module" error.
    pub(super) broken_modules: HashSet<String>,
}

impl Ctx<'_> {
    pub(super) fn err(&mut self, span: Range<usize>, message: impl Into<String>) {
        self.diags
            .push(Diagnostic::at_span(self.text, &span, message.into()));
    }

    pub(super) fn resolve(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        }
    }
}

pub(super) fn build(text: &str, file: &Path) -> Result<RigConfig, Vec<Diagnostic>> {
    let raw: RawFile = toml::from_str(text).map_err(|e| {
        let offset = e.span().map_or(0, |s| s.start);
        vec![Diagnostic::at(
            text,
            offset,
            e.message().trim_end().to_string(),
        )]
    })?;
    let dir = file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let mut cx = Ctx {
        text,
        dir,
        diags: Vec::new(),
        broken_modules: HashSet::new(),
    };
    let config = check(&mut cx, raw, text, file);
    let mut diags = cx.diags;
    if diags.is_empty() {
        Ok(config)
    } else {
        diags.sort_by(|a, b| (&a.file, a.line, a.col).cmp(&(&b.file, b.line, b.col)));
        Err(diags)
    }
}

fn check(cx: &mut Ctx<'_>, raw: RawFile, text: &str, file: &Path) -> RigConfig {
    let rig_span = raw.rig.span();
    let rig = raw.rig.into_inner();

    let period_ms = *rig.period_ms.get_ref();
    // NaN fails this test too, and never reaches Duration (which would panic on it).
    let period = if (0.1..=1000.0).contains(&period_ms) {
        Duration::from_secs_f64(period_ms / 1000.0)
    } else {
        cx.err(
            rig.period_ms.span(),
            format!("period_ms must be within 0.1…1000 ms, got {period_ms}"),
        );
        Duration::from_millis(5)
    };
    let supply_v = *rig.supply_v.get_ref();
    if !(supply_v > 0.0 && supply_v <= 60.0) {
        cx.err(
            rig.supply_v.span(),
            format!("supply_v must be more than 0 and at most 60 V, got {supply_v}"),
        );
    }
    let configuration = rig.configuration.as_ref().and_then(|c| {
        let found = RobotConfiguration::from_name(c.get_ref());
        if found.is_none() {
            cx.err(
                c.span(),
                format!(
                    "unknown configuration `{}`, expected one of diff2, diff4, omni3, omni4, mecanum4",
                    c.get_ref()
                ),
            );
        }
        found
    });

    let command = raw
        .command
        .map_or(CommandProfile::None, |c| command_profile(cx, c));
    let stream = raw.stream.map_or(
        StreamConfig {
            enabled: true,
            socket: None,
        },
        |s| StreamConfig {
            enabled: s.enabled.unwrap_or(true),
            socket: s.socket.map(|p| cx.resolve(&p)),
        },
    );
    let recording = super::recording::recording(cx, raw.recording);

    let module_spans = super::dynamixel::module_spans(&raw.module);
    let modules = named(cx, "module", raw.module, |m| &m.name, module);
    super::dynamixel::check_wires(cx, &modules, &module_spans);
    // Modules on rig's protocol stop their motor when commands stop for the watchdog's time; a
    // tick that slow would stop them between commands. (A Dynamixel's Bus Watchdog(98) is off
    // unless set, and rig leaves it off.)
    let protocol_module = modules
        .iter()
        .find(|(m, _)| !matches!(m.transport, Transport::Dynamixel { .. }));
    if let Some((m, _)) = protocol_module {
        if period >= rig_drivers::link::WATCHDOG {
            cx.err(
                rig.period_ms.span(),
                format!(
                    "a {} ms tick is too slow for drive module `{}`: a module stops its motor \
                     after {} ms without a COMMAND (the protocol's watchdog, docs/protocol.md); \
                     use a period below {} ms",
                    period.as_secs_f64() * 1e3,
                    m.name,
                    rig_drivers::link::WATCHDOG.as_millis(),
                    rig_drivers::link::WATCHDOG.as_millis()
                ),
            );
        }
    }
    let ads1115 = named(cx, "ads1115", raw.ads1115, |a| &a.name, ads);
    let mut addresses: HashMap<(I2cBus, u8), Range<usize>> = HashMap::new();
    for (a, span) in &ads1115 {
        addresses.insert((a.bus.clone(), a.address), span.clone());
    }
    // Count the tables as written: a wheel dropped for an error of its own has been reported
    // already and must not also make the count look wrong.
    let wheel_tables = raw.wheel.len();
    let wheels = super::wheels::wheels(cx, raw.wheel, &modules, &ads1115, &mut addresses);

    if let Some(c) = configuration {
        if wheel_tables != c.wheel_count() {
            let span = rig.configuration.as_ref().map_or(rig_span, Spanned::span);
            cx.err(
                span,
                format!(
                    "configuration {} has {} wheels but the file has {} [[wheel]] tables",
                    c.name(),
                    c.wheel_count(),
                    wheel_tables
                ),
            );
        }
    }

    let ads_spans: Vec<Range<usize>> = ads1115.iter().map(|(_, s)| s.clone()).collect();
    let config = RigConfig {
        file: file.to_path_buf(),
        text: text.to_string(),
        name: rig.name.unwrap_or_else(|| file.display().to_string()),
        configuration,
        period,
        supply_v,
        output_dir: cx.resolve(rig.output_dir.as_deref().unwrap_or("recordings")),
        virtual_time: rig.virtual_time.unwrap_or(false),
        command,
        stream,
        recording,
        modules: modules.into_iter().map(|(m, _)| m).collect(),
        ads1115: ads1115.into_iter().map(|(a, _)| a).collect(),
        wheels,
    };
    // Every ADS1115 must convert all its inputs within one tick (checked only on an otherwise
    // sound file: a plan built from broken tables would report their faults twice).
    let sound = cx.diags.is_empty();
    for (i, span) in ads_spans.into_iter().enumerate().filter(|_| sound) {
        if let Some(plan) = config.scan_plan(i) {
            if let Err(e) = plan.check(config.period) {
                cx.err(
                    span,
                    format!(
                        "the scan of ADS1115 `{}` does not fit the {} ms tick: {e}",
                        config.ads1115[i].name,
                        config.period.as_secs_f64() * 1e3
                    ),
                );
            }
        }
    }
    config
}

fn command_profile(cx: &mut Ctx<'_>, c: Spanned<RawCommand>) -> CommandProfile {
    let c = c.into_inner();
    let duty = c.duty.as_ref().map_or(0.3, |d| {
        let v = *d.get_ref();
        if !(-1.0..=1.0).contains(&v) {
            cx.err(d.span(), format!("duty must be within -1…1, got {v}"));
        }
        v.clamp(-1.0, 1.0)
    });
    let mut seconds = |s: &Option<Spanned<f64>>, default: f64, key: &str| {
        s.as_ref().map_or(Duration::from_secs_f64(default), |s| {
            let v = *s.get_ref();
            if !(v > 0.0 && v <= 3600.0) {
                cx.err(
                    s.span(),
                    format!("{key} must be more than 0 s and at most 3600 s, got {v}"),
                );
                return Duration::from_secs_f64(default);
            }
            Duration::from_secs_f64(v)
        })
    };
    let straight = seconds(&c.straight_s, 2.0, "straight_s");
    let turn = seconds(&c.turn_s, 1.0, "turn_s");
    match c.profile.get_ref().as_str() {
        "none" => CommandProfile::None,
        "constant" => CommandProfile::Constant { duty },
        "square" => CommandProfile::Square {
            duty,
            straight,
            turn,
        },
        other => {
            cx.err(
                c.profile.span(),
                format!("unknown command profile `{other}`, expected none, constant or square"),
            );
            CommandProfile::None
        }
    }
}

/// Build each table and reject repeated names, pointing at the second one.
fn named<R, T>(
    cx: &mut Ctx<'_>,
    what: &str,
    raws: Vec<Spanned<R>>,
    name: impl Fn(&R) -> &Spanned<String>,
    build: impl Fn(&mut Ctx<'_>, &R) -> Option<T>,
) -> Vec<(T, Range<usize>)> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for r in raws {
        let span = r.span();
        let r = r.into_inner();
        let n = name(&r);
        if n.get_ref().is_empty() {
            cx.err(n.span(), format!("a {what} needs a non-empty name"));
        } else if let Some(line) = seen.get(n.get_ref()) {
            cx.err(
                n.span(),
                format!(
                    "{what} `{}` is defined twice (first on line {line})",
                    n.get_ref()
                ),
            );
        } else {
            let line = super::line_col(cx.text, n.span().start).0;
            seen.insert(n.get_ref().clone(), line);
        }
        let _ = span;
        if let Some(t) = build(cx, &r) {
            out.push((t, n.span()));
        } else if what == "module" {
            cx.broken_modules.insert(n.get_ref().clone());
        }
    }
    out
}

pub(super) fn int_in<T: TryFrom<i64>>(
    cx: &mut Ctx<'_>,
    v: &Spanned<i64>,
    lo: i64,
    hi: i64,
    what: &str,
) -> Option<T> {
    let x = *v.get_ref();
    if x < lo || x > hi {
        cx.err(
            v.span(),
            format!("{what} must be within {lo}…{hi}, got {x}"),
        );
        return None;
    }
    T::try_from(x).ok()
}

pub(super) fn not_for<T>(
    cx: &mut Ctx<'_>,
    field: &Option<Spanned<T>>,
    key: &str,
    applies_to: &str,
) {
    if let Some(f) = field {
        cx.err(f.span(), format!("`{key}` applies only to {applies_to}"));
    }
}

pub(super) fn required<'a, T>(
    cx: &mut Ctx<'_>,
    field: &'a Option<Spanned<T>>,
    at: Range<usize>,
    message: &str,
) -> Option<&'a Spanned<T>> {
    if field.is_none() {
        cx.err(at, message.to_string());
    }
    field.as_ref()
}

fn module(cx: &mut Ctx<'_>, m: &RawModule) -> Option<ModuleConfig> {
    let kind = m.kind.get_ref().as_str();
    let max_id = if kind == "dynamixel" { 252 } else { 126 };
    let id = int_in::<u8>(cx, &m.id, 0, max_id, "id");
    let baud = |cx: &mut Ctx<'_>, default: u32| {
        m.baud.as_ref().map_or(Some(default), |b| {
            int_in::<u32>(cx, b, 1200, 12_000_000, "baud")
        })
    };
    let transport = match kind {
        "serial" | "dynamixel" => {
            not_for(cx, &m.interface, "interface", "kind = \"can\"");
            not_for(cx, &m.seed, "seed", "kind = \"mock\"");
            not_for(cx, &m.drop_rate, "drop_rate", "kind = \"mock\"");
            not_for(cx, &m.corrupt_rate, "corrupt_rate", "kind = \"mock\"");
            not_for(cx, &m.drift_ppm, "drift_ppm", "kind = \"mock\"");
            not_for(cx, &m.sensor_gain, "sensor_gain", "kind = \"mock\"");
            not_for(cx, &m.sensor_offset_a, "sensor_offset_a", "kind = \"mock\"");
            let msg = format!("a {kind} module needs `port`, e.g. port = \"/dev/ttyUSB0\"");
            let port = required(cx, &m.port, m.kind.span(), &msg);
            let default_baud = if kind == "serial" { 115_200 } else { 57_600 };
            let baud = baud(cx, default_baud).filter(|_| {
                kind == "serial"
                    || m.baud
                        .as_ref()
                        .is_none_or(|b| super::dynamixel::check_baud(cx, b))
            });
            let port = PathBuf::from(port?.get_ref());
            let baud = baud?;
            if kind == "serial" {
                not_for(
                    cx,
                    &m.fast_sync_read,
                    "fast_sync_read",
                    "kind = \"dynamixel\"",
                );
                Transport::Serial { port, baud }
            } else {
                Transport::Dynamixel {
                    port,
                    baud,
                    fast_sync_read: m.fast_sync_read.as_ref().is_some_and(|f| *f.get_ref()),
                }
            }
        }
        "can" => {
            not_for(cx, &m.port, "port", "kind = \"serial\" or \"dynamixel\"");
            not_for(cx, &m.baud, "baud", "kind = \"serial\" or \"dynamixel\"");
            not_for(
                cx,
                &m.fast_sync_read,
                "fast_sync_read",
                "kind = \"dynamixel\"",
            );
            not_for(cx, &m.seed, "seed", "kind = \"mock\"");
            not_for(cx, &m.drop_rate, "drop_rate", "kind = \"mock\"");
            not_for(cx, &m.corrupt_rate, "corrupt_rate", "kind = \"mock\"");
            not_for(cx, &m.drift_ppm, "drift_ppm", "kind = \"mock\"");
            not_for(cx, &m.sensor_gain, "sensor_gain", "kind = \"mock\"");
            not_for(cx, &m.sensor_offset_a, "sensor_offset_a", "kind = \"mock\"");
            let interface = required(
                cx,
                &m.interface,
                m.kind.span(),
                "a can module needs `interface`, e.g. interface = \"can0\"",
            )?;
            Transport::Can {
                interface: interface.get_ref().clone(),
            }
        }
        "mock" => {
            not_for(cx, &m.port, "port", "kind = \"serial\" or \"dynamixel\"");
            not_for(cx, &m.baud, "baud", "kind = \"serial\" or \"dynamixel\"");
            not_for(
                cx,
                &m.fast_sync_read,
                "fast_sync_read",
                "kind = \"dynamixel\"",
            );
            not_for(cx, &m.interface, "interface", "kind = \"can\"");
            let seed = match &m.seed {
                Some(s) => int_in::<u64>(cx, s, 0, i64::MAX, "seed")?,
                None => u64::from(id.unwrap_or(0)),
            };
            let mut fraction = |v: &Option<Spanned<f64>>, key: &str| {
                v.as_ref().map_or(0.0, |r| {
                    let x = *r.get_ref();
                    if !(0.0..=1.0).contains(&x) {
                        cx.err(r.span(), format!("{key} must be within 0…1, got {x}"));
                    }
                    x.clamp(0.0, 1.0)
                })
            };
            let drop_rate = fraction(&m.drop_rate, "drop_rate");
            let corrupt_rate = fraction(&m.corrupt_rate, "corrupt_rate");
            let drift_ppm = m.drift_ppm.as_ref().map_or(40.0, |d| {
                let x = *d.get_ref();
                if x.is_nan() || x.abs() > 10_000.0 {
                    cx.err(
                        d.span(),
                        format!("drift_ppm must be within ±10000, got {x}"),
                    );
                }
                x
            });
            // The sensor chain's own error, for calibrations to find: a gain within what a
            // mis-set PGA or a wrong part could make of it, an offset within the sensor's span.
            let sensor_gain = m.sensor_gain.as_ref().map_or(1.0, |g| {
                let x = *g.get_ref();
                if !(0.5..=2.0).contains(&x) {
                    cx.err(
                        g.span(),
                        format!("sensor_gain must be within 0.5…2, got {x}"),
                    );
                }
                x
            });
            let sensor_offset_a = m.sensor_offset_a.as_ref().map_or(0.0, |o| {
                let x = *o.get_ref();
                if !(-5.0..=5.0).contains(&x) {
                    cx.err(
                        o.span(),
                        format!("sensor_offset_a must be within ±5 A, got {x}"),
                    );
                }
                x
            });
            Transport::Mock {
                seed,
                drop_rate,
                corrupt_rate,
                drift_ppm,
                sensor_gain,
                sensor_offset_a,
            }
        }
        other => {
            cx.err(
                m.kind.span(),
                format!("unknown module kind `{other}`, expected serial, can, dynamixel or mock"),
            );
            return None;
        }
    };
    Some(ModuleConfig {
        name: m.name.get_ref().clone(),
        id: id?,
        transport,
    })
}

pub(super) fn bus(s: &str) -> I2cBus {
    if s == "mock" {
        I2cBus::Mock
    } else {
        I2cBus::Linux(PathBuf::from(s))
    }
}

fn ads(cx: &mut Ctx<'_>, a: &RawAds1115) -> Option<Ads1115Config> {
    let address = int_in::<u8>(cx, &a.address, 0x48, 0x4B, "an ADS1115 address");
    let data_rate_sps = match &a.data_rate_sps {
        None => Some(860),
        Some(r) => {
            let v = *r.get_ref();
            let found = ADS_RATES_SPS.iter().copied().find(|&x| i64::from(x) == v);
            if found.is_none() {
                cx.err(
                    r.span(),
                    format!(
                        "data_rate_sps must be one of 8, 16, 32, 64, 128, 250, 475, 860, got {v}"
                    ),
                );
            }
            found
        }
    };
    let full_scale_v = match &a.full_scale_v {
        None => Some(4.096),
        Some(f) => {
            let v = *f.get_ref();
            let found = ADS_FULL_SCALES_V
                .iter()
                .copied()
                .find(|&x| (x - v).abs() < 1e-9);
            if found.is_none() {
                cx.err(
                    f.span(),
                    format!(
                        "full_scale_v must be one of 6.144, 4.096, 2.048, 1.024, 0.512, 0.256, got {v}"
                    ),
                );
            }
            found
        }
    };
    let mode = match a.mode.as_ref().map(|m| (m.get_ref().as_str(), m.span())) {
        None | Some(("single_shot", _)) => Some(AdsMode::SingleShot),
        Some(("continuous", _)) => Some(AdsMode::Continuous),
        Some((other, span)) => {
            cx.err(
                span,
                format!("unknown mode `{other}`, expected single_shot or continuous"),
            );
            None
        }
    };
    let i2c_khz = match &a.i2c_khz {
        None => Some(400),
        Some(k) => match *k.get_ref() {
            100 => Some(100),
            400 => Some(400),
            v => {
                cx.err(
                    k.span(),
                    format!("i2c_khz must be 100 or 400 (the bus clock rig plans the scan for), got {v}"),
                );
                // Keep the chip, so wheels naming it get no knock-on "unknown ADS1115" error.
                Some(400)
            }
        },
    };
    // A bad setting is already an error at its own line; keep the chip with the default in its
    // place, so wheels naming it get no knock-on "unknown ADS1115" error.
    Some(Ads1115Config {
        name: a.name.get_ref().clone(),
        bus: bus(a.bus.get_ref()),
        address: address.unwrap_or(0x48),
        data_rate_sps: data_rate_sps.unwrap_or(860),
        full_scale_v: full_scale_v.unwrap_or(4.096),
        mode: mode.unwrap_or(AdsMode::SingleShot),
        i2c_khz: i2c_khz.unwrap_or(400),
    })
}
