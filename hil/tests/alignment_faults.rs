//! Alignment on injected faults, through the whole mock chain in virtual time: a mock robot
//! with the model's own dynamics plus a lag, module clocks drifting 200 ppm, ACS712 noise and
//! 1 % frame loss; and what a robot whose dynamics differ from the model does to the lag.
//!
//! What the chain adds to the injected lag: the COMMAND frame's time on the 115 200 baud wire
//! (the module acts on a command when its last byte is in), computed here from the frame's
//! encoded length, not fitted. The analysis finds motor + wire delay; the tests compare it with
//! the injected lag plus that wire time.
//!
//! Found by measuring (seed 1, 7.5 ms injected, 8.715 ms expected): before, the lag came
//! back 10.757 ms (wheels 10.30 and 11.31 ms). Every module's plant is a handle on one shared
//! robot, and the tick polls the modules one after the other; the first module's poll advanced
//! the robot to the tick's time, so the second module's samples from inside that tick read the
//! current of the tick's end, not of their own times. Each wheel now reads its current at its
//! own time from the robot's per-step history (9.35 ms), and a drive change inside one of the
//! robot's 1 ms steps takes effect at its own time, not at the next step (8.875 ms).
//!
//! Left open: each wheel's own lag scatters more (8.26 and 9.84 ms). The diff2 model's
//! currents step within 0.1 ms (L/R) and 5 ms samples cannot place such an edge inside a tick;
//! the mean of the wheels' correlations cancels much of that.

use std::path::Path;

use rig_clock::Clock;
use rig_daq::config::RigConfig;
use rig_daq::daemon::RecordOptions;
use rig_hil::analysis::{analyze, AnalysisOptions, RunAnalysis, RunInput};
use rig_hil::mock_robot::MockRobotOptions;
use rig_hil::session::{run_hil, HilRun};

const DIFF2: &str = include_str!("../../configs/mock-diff2.toml");

/// A mock robot that is the model but for its lag: what alignment must recover.
fn exact_robot(lag_s: f64) -> MockRobotOptions {
    MockRobotOptions {
        friction_scale: 1.0,
        inertia_scale: 1.0,
        com_offset_m: (0.0, 0.0),
        lag_s,
        reversal_spike_a: 0.0,
        ..MockRobotOptions::default()
    }
}

/// The diff2 mock rig with every module drifting `drift_ppm`, losing `drop_rate` of its
/// frames, its noise and loss drawn from `seed`.
fn rig(drift_ppm: f64, drop_rate: f64, seed: u64) -> RigConfig {
    let text = DIFF2.replace(
        "kind = \"mock\"",
        &format!(
            "kind = \"mock\"\ndrift_ppm = {drift_ppm}\ndrop_rate = {drop_rate}\nseed = {seed}"
        ),
    );
    RigConfig::parse(&text, Path::new("rig.toml")).unwrap()
}

/// One HIL run of diff2's square on `config` behind `robot`, read back and analysed.
fn chain(config: &RigConfig, robot: MockRobotOptions, dir: &Path) -> (RunInput, RunAnalysis) {
    let mut run = HilRun::of_model("diff2", "square").unwrap();
    run.robot = Some(robot);
    run.record = RecordOptions {
        out_dir: Some(dir.to_path_buf()),
        file_name: Some("run.mcap".into()),
        virtual_time: Some(true),
        stream: false,
        clock_epoch_unix_ns: Some(1_800_000_000_000_000_000),
        ..RecordOptions::default()
    };
    let out = run_hil(config, Clock::virtual_clock(), run).unwrap();
    let input = rig_hil::recording::run_input(&out.summary.files[0]).unwrap();
    let analysis = analyze(&input, &AnalysisOptions::default()).unwrap();
    (input, analysis)
}

/// Two lags a whole tick apart, both half a tick off the grid, differ by that tick in the
/// analysis within 0.75 ms; and the module clocks' 200 ppm drift is found within 20 ppm
/// through the noise and the frame loss.
#[test]
fn a_lag_step_of_one_tick_and_200_ppm_drift_are_recovered_through_noise_and_frame_loss() {
    let dir = tempfile::tempdir().unwrap();
    for seed in [1, 2] {
        let mut lags = Vec::new();
        for lag_s in [0.0075, 0.0125] {
            let sub = dir.path().join(format!("{seed}-{lag_s}"));
            let (input, run) = chain(&rig(200.0, 0.01, seed), exact_robot(lag_s), &sub);
            for (module, drift) in &input.drift_ppm {
                assert!((drift - 200.0).abs() < 20.0, "{module}: {drift} ppm");
            }
            eprintln!(
                "seed {seed}: {:.2} ms injected, {:.3} ms found",
                lag_s * 1e3,
                run.lag_s * 1e3
            );
            lags.push(run.lag_s);
        }
        let step = lags[1] - lags[0];
        assert!(
            (step - 0.005).abs() < 7.5e-4,
            "seed {seed}: {:.3} ms for a 5 ms step",
            step * 1e3
        );
    }
}

/// The COMMAND frame's time on the mock module's wire, s: what the chain adds to the robot's
/// lag.
fn command_wire_s() -> f64 {
    use rig_drivers::link::{encode, Command, Message, Mode, MAX_WIRE};
    let mut buf = [0u8; MAX_WIRE];
    let command = Message::Command(Command {
        tick: 1000,
        mode: Mode::Duty,
        value: 4000,
    });
    let n = encode(&command, 1, &mut buf).unwrap();
    rig_drivers::mock::module::ModuleConfig::default()
        .wire_time(n)
        .as_secs_f64()
}

/// Issue 9's bound: a 7.5 ms lag and 200 ppm drift through ACS712 noise and 1 % frame loss
/// come back within 0.5 ms (injected lag plus the command's wire time) and 20 ppm, on two
/// seeds. The wheels' own lags are printed, not bounded (see the module docs).
#[test]
fn a_lag_of_7_5_ms_is_recovered_within_half_a_millisecond() {
    let dir = tempfile::tempdir().unwrap();
    let wire_s = command_wire_s();
    for seed in [1, 2] {
        let (input, run) = chain(
            &rig(200.0, 0.01, seed),
            exact_robot(0.0075),
            &dir.path().join(format!("{seed}")),
        );
        for (module, drift) in &input.drift_ppm {
            assert!((drift - 200.0).abs() < 20.0, "{module}: {drift} ppm");
        }
        let expected_s = 0.0075 + wire_s;
        eprintln!(
            "seed {seed}: 7.5 ms + {:.3} ms wire expected, {:.3} ms found (wheels {:?})",
            wire_s * 1e3,
            run.lag_s * 1e3,
            run.wheels.iter().map(|w| w.lag_s * 1e3).collect::<Vec<_>>()
        );
        assert!(
            (run.lag_s - expected_s).abs() < 5e-4,
            "seed {seed}: {:.3} ms found, {:.3} ms expected",
            run.lag_s * 1e3,
            expected_s * 1e3
        );
    }
}

/// A robot whose friction is 20 % and inertia 15 % off the model's (the default mock robot)
/// moves the correlation peak: its currents rise and fall on another time constant. The bias
/// against the exact robot at the same injected lag, printed (+0.14 ms), stays under 0.5 ms.
#[test]
fn dynamics_that_differ_from_the_model_bias_the_lag_within_a_bound() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig(200.0, 0.01, 1);
    for lag_s in [0.0075, 0.0125] {
        let (_, exact) = chain(
            &config,
            exact_robot(lag_s),
            &dir.path().join(format!("e{lag_s}")),
        );
        let robot = MockRobotOptions {
            lag_s,
            reversal_spike_a: 0.0,
            ..MockRobotOptions::default()
        };
        let (_, off) = chain(&config, robot, &dir.path().join(format!("o{lag_s}")));
        let bias = off.lag_s - exact.lag_s;
        eprintln!(
            "{:.2} ms injected: exact robot {:.3} ms, friction ×1.2 inertia ×1.15 {:.3} ms (bias {:+.3} ms)",
            lag_s * 1e3,
            exact.lag_s * 1e3,
            off.lag_s * 1e3,
            bias * 1e3
        );
        assert!(bias.abs() < 0.0005, "bias {:.3} ms", bias * 1e3);
    }
}

/// The lag from the FFT correlation and its parabola alone, without the refinement.
fn parabolic_lag_s(input: &RunInput) -> f64 {
    use rig_hil::analysis::align::{find_lags_with, reference_grid, resample};
    let mut series = Vec::new();
    let mut step = 0.0;
    for w in &input.wheels {
        let (grid, sim, step_s) = reference_grid(&w.simulated);
        step = step_s;
        let (offset, m) = resample(&w.measured, &grid);
        series.push((m.clone(), sim[offset..offset + m.len()].to_vec()));
    }
    let pairs: Vec<(&[f64], &[f64])> = series
        .iter()
        .map(|(m, s)| (m.as_slice(), s.as_slice()))
        .collect();
    let names: Vec<&str> = input.wheels.iter().map(|w| w.name.as_str()).collect();
    let max_lag = (0.5 / step + 1e-9).floor() as usize;
    find_lags_with(&names, &pairs, max_lag, step, false)
        .unwrap()
        .1
        .lag_s
}

/// The figures behind docs/hil.md's table: `cargo test -p rig-hil --test alignment_faults --
/// --ignored --nocapture`.
#[test]
#[ignore = "prints figures for the docs"]
fn lags_of_the_chain_by_injected_lag() {
    let dir = tempfile::tempdir().unwrap();
    for seed in [1, 2] {
        for lag_s in [0.0075, 0.0100, 0.0125, 0.0150] {
            let sub = dir.path().join(format!("{seed}-{lag_s}"));
            let (input, run) = chain(&rig(200.0, 0.01, seed), exact_robot(lag_s), &sub);
            eprintln!(
                "seed {seed} lag {:.2} ms -> {:.3} ms parabolic {:.3} ms (wheels {:?}), drift {:?}",
                lag_s * 1e3,
                run.lag_s * 1e3,
                parabolic_lag_s(&input) * 1e3,
                run.wheels
                    .iter()
                    .map(|w| (w.lag_s * 1e5).round() / 100.0)
                    .collect::<Vec<_>>(),
                input.drift_ppm
            );
        }
    }
}
