//! Hardware-in-the-loop for rig: the robot model (kinematics of the five configurations,
//! planar dynamics, DC motor), trajectories, energy, the analysis of measured against
//! simulated runs (alignment, comparison, reports) and AHP ranking; later the lockstep runner.
//! The model touches no hardware and can be used alone.
//!
//! The main types:
//! - [`Params`]: one configuration's parameters, from a TOML file or built in
//!   ([`Params::builtin`] for `diff2`, `diff4`, `omni3`, `omni4`, `mecanum4`).
//! - [`Kinematics`]: inverse (body twist → wheel speeds) and forward (wheel speeds → body twist).
//! - [`Trajectory`]: the 1 m square as the source drove each configuration (`square`), the
//!   square with turns for every one (`square-turns`), or a user path from a CSV file.
//! - [`Simulator`]: steps body dynamics and motors at a fixed internal step and samples a
//!   [`Series`] at the 5 ms tick; [`Summary`] reduces it to currents, energy and mean power.
//! - [`energy`]: energy by the signed, absolute and positive-only methods from plain slices,
//!   shared with the analysis of measured data.
//! - [`analysis`]: measured against simulated current after a run: alignment by FFT
//!   cross-correlation, error figures, energy, limits, CSV input, Markdown/SVG reports. Its
//!   errors are [`analysis::AnalysisError`].
//! - [`fit`]: parameter identification against target segment currents (`rig fit`).
//! - [`ahp`]: Saaty's analytic hierarchy process to rank configurations over criteria (with
//!   measured energies as one of them); errors are [`ahp::AhpError`].
//!
//! Conventions (see `docs/model.md`): body axes x forward, y left, z up; yaw counter-clockwise
//! positive; a positive wheel speed drives the wheel's hub along its drive direction.
//!
//! ```
//! use rig_hil::{Params, Simulator, Summary, Trajectory};
//! let params = Params::builtin("diff2").unwrap();
//! let path = Trajectory::square(&params);
//! let series = Simulator::new(&params, &path).unwrap().run().unwrap();
//! let summary = Summary::from_series(&series).unwrap();
//! assert_eq!(summary.wheels.len(), 2);
//! assert!(summary.energy_j.absolute > 0.0);
//! ```
#![deny(missing_docs)]

pub mod ahp;
pub mod analysis;
pub mod dynamics;
pub mod energy;
mod error;
pub mod fit;
pub mod kinematics;
pub mod lockstep;
mod math;
pub mod mock_robot;
pub mod motor;
pub mod params;
pub mod plot;
pub mod recording;
pub mod robot;
pub mod session;
pub mod simulate;
pub mod summary;
pub mod trajectory;

pub use error::{HilError, Result};
pub use kinematics::{Kinematics, Twist};
pub use params::Params;
pub use simulate::{Series, Simulator};
pub use summary::Summary;
pub use trajectory::Trajectory;

/// The floating-point type of the whole model.
pub type Scalar = f64;
