//! One module per subcommand: its clap `Args` and a `run` returning the exit code.

pub mod analyze;
pub mod calibrate;
pub mod check_config;
pub mod check_module;
pub mod demo;
pub mod export;
pub mod fit;
pub mod hil;
pub mod mock;
pub mod rank;
pub mod record;
pub mod recover;
pub mod sensors;
pub mod simulate;
pub mod tui;
pub mod watch;
