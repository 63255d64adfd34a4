//! From a checked config to live sources: one per drive module, ADS1115 and INA219.

use rig_clock::Clock;
use rig_drivers::ina219::Ina219;
use rig_drivers::link::{CanLink, Reconnect, ThreadedSerialLink};
use rig_drivers::scan::Ads1115Scan;

use crate::config::{CurrentSensor, I2cBus, ModuleConfig, RigConfig, Transport};
use crate::source::{
    open_dynamixel_chains, Ads1115Source, Ina219Source, ModuleChannel, ModuleSource, ScanWheel,
    Source, SourceError, SERIAL_IDENTIFY_WINDOW,
};

pub mod mock;

/// The sources of one rig, all on one clock.
pub struct Rig {
    /// The clock every source and the scheduler run on.
    pub clock: Clock,
    /// The sources, polled in this order every tick.
    pub sources: Vec<RigSource>,
}

/// A source and, for a drive module, the wheel it drives.
pub struct RigSource {
    /// The source.
    pub source: Box<dyn Source>,
    /// Position (0-based, in the config's wheel order) of the wheel this source drives, if it
    /// drives one: it gets that wheel's command every tick.
    pub drives: Option<usize>,
}

/// Open every device `config` names, on `clock`: drive modules first (in file order), then the
/// ADS1115s, then the INA219s. Mock modules and mock-bus chips are made here, on the same clock.
pub fn open_rig(config: &RigConfig, clock: Clock) -> Result<Rig, SourceError> {
    open_rig_with(config, clock, mock::MockPlants::default())
}

/// [`open_rig`], with the mock modules driving `plants` (a mock robot's wheels) instead of their
/// own DC motors.
pub fn open_rig_with(
    config: &RigConfig,
    clock: Clock,
    plants: mock::MockPlants,
) -> Result<Rig, SourceError> {
    let mut mocks = mock::MockRig::new(config, &clock, plants)?;
    let mut dynamixel = open_dynamixel_chains(config, &clock)?;
    let mut sources = Vec::new();
    for (i, m) in config.modules.iter().enumerate() {
        // The first wheel (in file order) on this module is the one its command drives.
        let drives = config.wheels.iter().position(|w| w.module == Some(i));
        let channels: Vec<ModuleChannel> = config
            .wheels
            .iter()
            .filter(|w| w.module == Some(i))
            .filter_map(|w| match w.current {
                CurrentSensor::Module { channel, sensor } => Some(ModuleChannel {
                    wheel: wheel_topic(w.n),
                    channel,
                    calibration: w.calibration,
                    acs712: sensor,
                }),
                _ => None,
            })
            .collect();
        let chained = dynamixel.remove(&i);
        let source = open_module(
            m,
            drives,
            channels,
            &clock,
            config.period,
            &mut mocks,
            chained,
        )?;
        sources.push(RigSource { source, drives });
    }
    for (i, a) in config.ads1115.iter().enumerate() {
        let Some(plan) = config.scan_plan(i) else {
            tracing::warn!("ads1115 {}: no wheel reads it; not scanned", a.name);
            continue;
        };
        let checked = plan.check(config.period).map_err(|e| SourceError::Open {
            device: format!("ads1115 {}", a.name),
            detail: e.to_string(),
        })?;
        let wheels: Vec<ScanWheel> = config
            .wheels
            .iter()
            .filter(|w| matches!(w.current, CurrentSensor::Acs712 { adc, .. } if adc == i))
            .map(|w| ScanWheel {
                wheel: wheel_topic(w.n),
                calibration: w.calibration,
            })
            .collect();
        let device = format!("ads1115 {} at {:#04x}", a.name, a.address);
        let addr_err = |e: rig_drivers::ads1115::AddressError| SourceError::Open {
            device: device.clone(),
            detail: e.to_string(),
        };
        let source: Box<dyn Source> = match &a.bus {
            I2cBus::Mock => {
                let bus = mocks.ads1115(config, i)?;
                let scan = Ads1115Scan::new(bus, checked).map_err(addr_err)?;
                Box::new(Ads1115Source::new(&a.name, scan, wheels, clock.clone()))
            }
            I2cBus::Linux(path) => {
                let bus = linux_bus(path, &device)?;
                let scan = Ads1115Scan::new(bus, checked).map_err(addr_err)?;
                Box::new(Ads1115Source::new(&a.name, scan, wheels, clock.clone()))
            }
        };
        sources.push(RigSource {
            source,
            drives: None,
        });
    }
    for (position, w) in config.wheels.iter().enumerate() {
        let CurrentSensor::Ina219 {
            bus,
            address,
            shunt_ohm,
            max_current_a,
        } = &w.current
        else {
            continue;
        };
        let name = format!("ina219-{}", w.n);
        let device = format!("ina219 at {address:#04x} (wheel {})", w.n);
        let open_err = |detail: String| SourceError::Open {
            device: device.clone(),
            detail,
        };
        let source: Box<dyn Source> = match bus {
            I2cBus::Mock => {
                let i2c = mocks.ina219(config, position, *address, *shunt_ohm)?;
                let chip = Ina219::new(i2c, *address, *shunt_ohm, *max_current_a)
                    .map_err(|e| open_err(e.to_string()))?;
                Box::new(Ina219Source::new(
                    &name,
                    chip,
                    wheel_topic(w.n),
                    w.calibration,
                    clock.clone(),
                ))
            }
            I2cBus::Linux(path) => {
                let i2c = linux_bus(path, &device)?;
                let chip = Ina219::new(i2c, *address, *shunt_ohm, *max_current_a)
                    .map_err(|e| open_err(e.to_string()))?;
                Box::new(Ina219Source::new(
                    &name,
                    chip,
                    wheel_topic(w.n),
                    w.calibration,
                    clock.clone(),
                ))
            }
        };
        sources.push(RigSource {
            source,
            drives: None,
        });
    }
    Ok(Rig { clock, sources })
}

/// Open one drive module; `chained` is its source when it sits on a Dynamixel chain (opened
/// before the modules).
fn open_module(
    m: &ModuleConfig,
    drives: Option<usize>,
    channels: Vec<ModuleChannel>,
    clock: &Clock,
    period: std::time::Duration,
    mocks: &mut mock::MockRig,
    chained: Option<Box<dyn Source>>,
) -> Result<Box<dyn Source>, SourceError> {
    let device = format!("module {}", m.name);
    let open_err = |e: &dyn std::fmt::Display| SourceError::Open {
        device: device.clone(),
        detail: e.to_string(),
    };
    Ok(match &m.transport {
        Transport::Serial { port, baud } => {
            let port = port.to_string_lossy();
            // Read on a thread of its own: frames stamped on arrival, a vanished port reopened
            // in the background, never on the tick.
            let link = ThreadedSerialLink::open(&port, *baud, Reconnect::default(), clock.clone())
                .map_err(|e| open_err(&e))?;
            Box::new(
                ModuleSource::open_within(
                    &m.name,
                    m.id,
                    link,
                    clock.clone(),
                    channels,
                    SERIAL_IDENTIFY_WINDOW,
                )?
                .with_period(period),
            )
        }
        Transport::Can { interface } => open_can(m, interface, channels, clock)?,
        // Opened as chains, one per port, before the modules (`open_dynamixel_chains`).
        Transport::Dynamixel { .. } => match chained {
            Some(source) => source,
            None => return Err(open_err(&"not on any Dynamixel chain")),
        },
        Transport::Mock { .. } => {
            let link = mocks.module_link(m, drives)?;
            Box::new(
                ModuleSource::open(&m.name, m.id, link, clock.clone(), channels)?
                    .with_period(period),
            )
        }
    })
}

#[cfg(target_os = "linux")]
fn open_can(
    m: &ModuleConfig,
    interface: &str,
    channels: Vec<ModuleChannel>,
    clock: &Clock,
) -> Result<Box<dyn Source>, SourceError> {
    let transport =
        rig_drivers::link::SocketCan::open(interface).map_err(|e| SourceError::Open {
            device: format!("module {}", m.name),
            detail: e.to_string(),
        })?;
    let link = CanLink::new(transport, clock.clone());
    Ok(Box::new(ModuleSource::open(
        &m.name,
        m.id,
        link,
        clock.clone(),
        channels,
    )?))
}

#[cfg(not(target_os = "linux"))]
fn open_can(
    m: &ModuleConfig,
    _interface: &str,
    _channels: Vec<ModuleChannel>,
    _clock: &Clock,
) -> Result<Box<dyn Source>, SourceError> {
    Err(SourceError::Open {
        device: format!("module {}", m.name),
        detail: "SocketCAN exists only on Linux".into(),
    })
}

/// Open a Linux I²C bus (errors name the path and the fix).
#[cfg(target_os = "linux")]
fn linux_bus(
    path: &std::path::Path,
    device: &str,
) -> Result<impl embedded_hal::i2c::I2c<Error = impl embedded_hal::i2c::Error> + Send, SourceError>
{
    rig_drivers::i2c::open(path).map_err(|e| SourceError::Open {
        device: device.to_string(),
        detail: e.to_string(),
    })
}

#[cfg(not(target_os = "linux"))]
fn linux_bus(
    path: &std::path::Path,
    device: &str,
) -> Result<rig_drivers::mock::bus::MockBus, SourceError> {
    Err(SourceError::Open {
        device: format!("{device} on {}", path.display()),
        detail: "Linux I2C buses exist only on Linux".into(),
    })
}

/// The topic's wheel field for wheel number `n` (the config allows 1…64).
pub(super) fn wheel_topic(n: u32) -> u8 {
    u8::try_from(n).unwrap_or(u8::MAX)
}
