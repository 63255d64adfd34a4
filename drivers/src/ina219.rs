//! INA219 shunt/bus monitor over I²C, through the `ina219` crate.
//!
//! [`Ina219`] wraps `ina219::SyncIna219` with an integer calibration chosen from the shunt and the
//! largest expected current (TI's procedure, datasheet SBOS448 "Programming the Calibration
//! Register"), and reads every register a measurement has, raw counts next to SI units.
//!
//! The crate is built with its `no_transaction` feature: a measurement reads its four registers
//! as four `write_read`s instead of one combined transaction, which the Raspberry Pi's bcm2835
//! I²C driver rejects ("only one read message supported, has to be last").
//!
//! ```
//! use rig_drivers::ina219::{calibration_register, choose_current_lsb_ua};
//!
//! // 0.1 Ω shunt, up to 3.2 A: a 100 µA current LSB and Cal = 4096.
//! assert_eq!(choose_current_lsb_ua(3.2), 100);
//! assert_eq!(calibration_register(100e-6, 0.1), 4096);
//! ```

use std::time::Duration;

use ina219::address::Address;
use ina219::calibration::{IntCalibration, MicroAmpere};
use ina219::errors::MeasurementError;
use ina219::SyncIna219;

pub use ina219::configuration::Configuration;

/// The default address (A0 = A1 = GND); the pins give 0x40..=0x4F.
pub const DEFAULT_ADDRESS: u8 = 0x40;

/// Cal = trunc(0.04096 / (Current_LSB × R_shunt)), bit 0 cleared (datasheet equation 1, Fig. 27).
pub fn calibration_register(current_lsb_a: f64, shunt_ohms: f64) -> u16 {
    let cal = (0.04096 / (current_lsb_a * shunt_ohms)).trunc();
    if !cal.is_finite() || cal < 0.0 {
        return 0;
    }
    (cal.min(f64::from(u16::MAX)) as u16) & !1
}

/// The finest 1-2-5 current LSB, in whole µA, that still covers `max_current_a`
/// (Current_LSB ≥ Max_Expected_I / 2¹⁵).
pub fn choose_current_lsb_ua(max_current_a: f64) -> i64 {
    let min_ua = (max_current_a.abs() / 32768.0 * 1e6).max(1.0);
    let mut decade = 1i64;
    loop {
        for m in [1, 2, 5] {
            let lsb = m * decade;
            if lsb as f64 >= min_ua {
                return lsb;
            }
        }
        decade = decade.saturating_mul(10);
        if decade > 1_000_000_000 {
            return decade;
        }
    }
}

/// Why a shunt of `shunt_ohms` cannot measure currents up to `max_current_a`, if it cannot: the
/// shunt would drop more than the ±320 mV of the widest PGA range, or no calibration register
/// value exists for that shunt and current LSB. `None` when the pair works. For config checks,
/// before any chip is touched.
pub fn calibration_problem(shunt_ohms: f64, max_current_a: f64) -> Option<String> {
    const MAX_SHUNT_V: f64 = 0.32;
    let drop_v = shunt_ohms * max_current_a;
    if !(drop_v.is_finite() && drop_v > 0.0) {
        return Some(format!(
            "shunt_ohm {shunt_ohms} and max_current_a {max_current_a} must both be more than 0"
        ));
    }
    // A relative margin for the float product: 0.1 Ω × 3.2 A is exactly the full scale.
    if drop_v > MAX_SHUNT_V * (1.0 + 1e-9) {
        return Some(format!(
            "a {shunt_ohms} Ω shunt drops {:.0} mV at {max_current_a} A, more than the INA219's \
             ±320 mV: it would saturate at {:.3} A",
            drop_v * 1e3,
            MAX_SHUNT_V / shunt_ohms
        ));
    }
    let current_lsb_ua = choose_current_lsb_ua(max_current_a);
    let shunt_uohm = (shunt_ohms * 1e6).round();
    let ok = shunt_uohm >= 1.0
        && shunt_uohm <= f64::from(u32::MAX)
        && IntCalibration::new(MicroAmpere(current_lsb_ua), shunt_uohm as u32).is_some();
    (!ok).then(|| {
        format!(
            "no INA219 calibration exists for a {shunt_ohms} Ω shunt with a {current_lsb_ua} µA \
             current LSB (max_current_a {max_current_a})"
        )
    })
}

/// One INA219 measurement: raw register counts and SI values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ina219Reading {
    /// Shunt voltage register, 10 µV counts.
    pub shunt_raw: i16,
    /// Bus voltage register bits 15:3, 4 mV counts.
    pub bus_raw: u16,
    /// Current register, in current-LSB counts.
    pub current_raw: i64,
    /// Power register, in power-LSB counts.
    pub power_raw: i64,
    /// Shunt voltage, volts.
    pub shunt_voltage_v: f64,
    /// Bus voltage, volts.
    pub bus_voltage_v: f64,
    /// Current from the chip's Current register, amps.
    pub current_a: f64,
    /// Power from the chip's Power register, watts.
    pub power_w: f64,
}

/// Errors of the INA219 wrapper, generic over the bus error `E`.
#[derive(Debug, thiserror::Error)]
pub enum Error<E: embedded_hal::i2c::Error> {
    /// The bus failed.
    #[error("I2C error talking to the INA219 at 0x{address:02X}: {}", crate::i2c::explain(source.kind()))]
    I2c {
        /// 7-bit address.
        address: u8,
        /// The bus error.
        source: E,
    },
    /// Not an INA219 address.
    #[error("0x{address:02X} is not an INA219 address (the A0/A1 pins give 0x40..=0x4F)")]
    BadAddress {
        /// The address asked for.
        address: u8,
    },
    /// The shunt and current range give no valid calibration register.
    #[error(
        "no INA219 calibration for a {shunt_ohms} Ω shunt with a {current_lsb_ua} µA current LSB \
         (Cal = 0.04096 / (LSB × R) must lie in 2..=65535)"
    )]
    Calibration {
        /// Shunt resistance, ohms.
        shunt_ohms: f64,
        /// Current LSB tried, µA.
        current_lsb_ua: i64,
    },
    /// The chip did not behave like an INA219 after reset.
    #[error("INA219 at 0x{address:02X} failed its initialisation: {reason}")]
    Init {
        /// 7-bit address.
        address: u8,
        /// What the driver reported.
        reason: String,
    },
    /// A register held a value outside the configured range.
    #[error("INA219 at 0x{address:02X}: {what}")]
    OutOfRange {
        /// 7-bit address.
        address: u8,
        /// The driver's description.
        what: String,
    },
    /// The chip flagged a current/power overflow (OVF): the current exceeds the calibration's range.
    #[error(
        "INA219 at 0x{address:02X}: current/power overflow at shunt {shunt_uv} µV, bus {bus_mv} mV \
         (current above {max_current_a:.3} A for this calibration)"
    )]
    Overflow {
        /// 7-bit address.
        address: u8,
        /// Shunt voltage, µV.
        shunt_uv: i32,
        /// Bus voltage, mV.
        bus_mv: u16,
        /// Largest current the calibration represents, amps.
        max_current_a: f64,
    },
    /// The shunt voltage sat at the edge of its PGA range: the current is at least this much,
    /// so the reading is no measurement. (rig's calibration rounds the current LSB up, so the
    /// shunt ADC saturates before the current register overflows and OVF never comes first.)
    #[error(
        "INA219 at 0x{address:02X}: shunt voltage saturated at {shunt_uv} µV, the edge of its \
         ±{range_mv} mV range (the current is {max_current_a:.3} A or more)"
    )]
    Saturated {
        /// 7-bit address.
        address: u8,
        /// Shunt voltage read, µV.
        shunt_uv: i32,
        /// The PGA range, mV.
        range_mv: u16,
        /// The current the range's edge stands for with this shunt, amps.
        max_current_a: f64,
    },
    /// The current register read 0 for a shunt voltage that gives a current: the chip lost its
    /// calibration register (a brown-out resets it to 0). The driver has written it again; the
    /// next conversion reads true.
    #[error(
        "INA219 at 0x{address:02X}: current register 0 at shunt {shunt_uv} µV (about \
         {expected_a:.3} A): the chip had lost its calibration; written again"
    )]
    CalibrationLost {
        /// 7-bit address.
        address: u8,
        /// Shunt voltage read, µV.
        shunt_uv: i32,
        /// The current that shunt voltage stands for, amps.
        expected_a: f64,
    },
}

/// Current-register counts below which a 0 is taken as a current near 0, not a lost
/// calibration: a conversion that ends between the driver's reads of the shunt and current
/// registers can pair a small shunt voltage with the next conversion's 0.
const LOST_CALIBRATION_MIN_COUNTS: i64 = 16;

/// The shunt register's full scale for a PGA range, in its 10 µV counts (datasheet Table 7).
fn shunt_full_scale_counts(range: ina219::configuration::ShuntVoltageRange) -> i32 {
    use ina219::configuration::ShuntVoltageRange as R;
    match range {
        R::Fsr40mv => 4_000,
        R::Fsr80mv => 8_000,
        R::Fsr160mv => 16_000,
        R::Fsr320mv => 32_000,
    }
}

/// An INA219 with an integer calibration, driven through `ina219`.
pub struct Ina219<I2C> {
    dev: SyncIna219<I2C, IntCalibration>,
    address: u8,
    calibration: IntCalibration,
    shunt_ohms: f64,
    configuration: Configuration,
}

impl<I2C, E> Ina219<I2C>
where
    I2C: embedded_hal::i2c::I2c<Error = E>,
    E: embedded_hal::i2c::Error,
{
    /// Resets the chip at `address`, checks it, and writes the calibration for a shunt of
    /// `shunt_ohms` and currents up to `max_current_a`.
    pub fn new(
        i2c: I2C,
        address: u8,
        shunt_ohms: f64,
        max_current_a: f64,
    ) -> Result<Self, Error<E>> {
        let addr = Address::from_byte(address).map_err(|_| Error::BadAddress { address })?;
        let current_lsb_ua = choose_current_lsb_ua(max_current_a);
        let shunt_uohm = (shunt_ohms * 1e6).round();
        let calibration = if shunt_uohm >= 1.0 && shunt_uohm <= f64::from(u32::MAX) {
            IntCalibration::new(MicroAmpere(current_lsb_ua), shunt_uohm as u32)
        } else {
            None
        }
        .ok_or(Error::Calibration {
            shunt_ohms,
            current_lsb_ua,
        })?;
        let dev =
            SyncIna219::new_calibrated(i2c, addr, calibration).map_err(|e| match e.reason {
                ina219::errors::InitializationErrorReason::I2cError(source) => {
                    Error::I2c { address, source }
                }
                other => Error::Init {
                    address,
                    reason: format!("{other:?}"),
                },
            })?;
        Ok(Ina219 {
            dev,
            address,
            calibration,
            shunt_ohms,
            configuration: Configuration::default(),
        })
    }

    /// Writes a configuration (ranges, ADC resolution/averaging, mode).
    pub fn set_configuration(&mut self, configuration: Configuration) -> Result<(), Error<E>> {
        self.dev
            .set_configuration(configuration)
            .map_err(|source| Error::I2c {
                address: self.address,
                source,
            })?;
        self.configuration = configuration;
        Ok(())
    }

    /// Starts a conversion in triggered modes (re-writes the configuration).
    pub fn trigger(&mut self) -> Result<(), Error<E>> {
        self.set_configuration(self.configuration)
    }

    /// The next measurement, or `None` when the chip has no new one (CNVR clear).
    pub fn read(&mut self) -> Result<Option<Ina219Reading>, Error<E>> {
        let address = self.address;
        let m = match self.dev.next_measurement() {
            Ok(None) => return Ok(None),
            Ok(Some(m)) => m,
            Err(MeasurementError::I2cError(source)) => return Err(Error::I2c { address, source }),
            Err(MeasurementError::MathOverflow(m)) => {
                return Err(Error::Overflow {
                    address,
                    shunt_uv: m.shunt_voltage.shunt_voltage_uv(),
                    bus_mv: m.bus_voltage.voltage_mv(),
                    max_current_a: self.max_current_a(),
                })
            }
            Err(e) => {
                return Err(Error::OutOfRange {
                    address,
                    what: format!("{e:?}"),
                })
            }
        };
        let lsb_ua = self.calibration.current_lsb().0;
        let plsb_uw = self.calibration.power_lsb().0;
        let shunt_10uv = m.shunt_voltage.shunt_voltage_10uv();
        let full_scale = shunt_full_scale_counts(self.configuration.shunt_voltage_range);
        if i32::from(shunt_10uv).abs() >= full_scale {
            return Err(Error::Saturated {
                address,
                shunt_uv: m.shunt_voltage.shunt_voltage_uv(),
                range_mv: (full_scale / 100) as u16,
                max_current_a: f64::from(full_scale) * 1e-5 / self.shunt_ohms,
            });
        }
        let current_raw = m.current.0 / lsb_ua.max(1);
        // Datasheet equation 3: Current = Shunt × Cal / 4096.
        let expected = i64::from(shunt_10uv) * i64::from(self.calibration.as_bits()) / 4096;
        if current_raw == 0 && expected.abs() >= LOST_CALIBRATION_MIN_COUNTS {
            self.dev
                .calibrate(self.calibration)
                .map_err(|source| Error::I2c { address, source })?;
            return Err(Error::CalibrationLost {
                address,
                shunt_uv: m.shunt_voltage.shunt_voltage_uv(),
                expected_a: expected as f64 * lsb_ua as f64 * 1e-6,
            });
        }
        Ok(Some(Ina219Reading {
            shunt_raw: shunt_10uv,
            bus_raw: m.bus_voltage.voltage_4mv(),
            current_raw,
            power_raw: m.power.0 / plsb_uw.max(1),
            shunt_voltage_v: f64::from(m.shunt_voltage.shunt_voltage_uv()) * 1e-6,
            bus_voltage_v: f64::from(m.bus_voltage.voltage_mv()) * 1e-3,
            current_a: m.current.0 as f64 * 1e-6,
            power_w: m.power.0 as f64 * 1e-6,
        }))
    }

    /// The calibration register value written.
    pub fn calibration_bits(&self) -> u16 {
        self.calibration.as_bits()
    }

    /// Current LSB, amps.
    pub fn current_lsb_a(&self) -> f64 {
        self.calibration.current_lsb().0 as f64 * 1e-6
    }

    /// Power LSB (20 × current LSB), watts.
    pub fn power_lsb_w(&self) -> f64 {
        self.calibration.power_lsb().0 as f64 * 1e-6
    }

    /// The largest current the calibration represents: Current_LSB × 32767, amps.
    pub fn max_current_a(&self) -> f64 {
        self.current_lsb_a() * 32767.0
    }

    /// The shunt resistance, ohms.
    pub fn shunt_ohms(&self) -> f64 {
        self.shunt_ohms
    }

    /// One conversion cycle of the configuration set (shunt then bus), typical.
    pub fn conversion_time(&self) -> Option<Duration> {
        self.configuration
            .conversion_time_us()
            .map(|us| Duration::from_micros(u64::from(us)))
    }

    /// Gives the bus back.
    pub fn release(self) -> I2C {
        self.dev.destroy()
    }
}
