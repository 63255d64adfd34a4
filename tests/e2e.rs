//! End-to-end tests of the `rig` binary against the mock rig: `record` in virtual and real time
//! (read back by rig's reader, by the Python `mcap` package and by Foxglove's TypeScript libraries), rotation, file-size limits,
//! SIGTERM, `watch`, `tui` (in tmux), `demo`, `check-config`, `simulate`, and the example recordings.
//!
//! One test binary; the helpers are in `e2e/util.rs`.

#[path = "e2e/calibrate_cli.rs"]
mod calibrate_cli;
#[path = "e2e/cli.rs"]
mod cli;
#[path = "e2e/damaged_mcap.rs"]
mod damaged_mcap;
#[path = "e2e/export_cli.rs"]
mod export_cli;
#[path = "e2e/fit_cli.rs"]
mod fit_cli;
#[path = "e2e/foxglove.rs"]
mod foxglove;
#[path = "e2e/hil_cli.rs"]
mod hil_cli;
#[path = "e2e/hil_lockstep.rs"]
mod hil_lockstep;
#[path = "e2e/output_faults.rs"]
mod output_faults;
#[path = "../daq/tests/common/mod.rs"]
mod python_probe;
#[path = "e2e/real_time.rs"]
mod real_time;
#[path = "e2e/record_cli.rs"]
mod record_cli;
#[path = "e2e/recordings.rs"]
mod recordings;
#[path = "e2e/security.rs"]
mod security;
#[path = "e2e/simulate_cli.rs"]
mod simulate_cli;
#[path = "e2e/soak.rs"]
mod soak;
#[path = "e2e/tui_cli.rs"]
mod tui_cli;
#[path = "e2e/util.rs"]
mod util;
#[path = "e2e/virtual_time.rs"]
mod virtual_time;
#[path = "e2e/wall_clock.rs"]
mod wall_clock;
