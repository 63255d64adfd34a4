//! Simulation speed: simulated seconds per wall-clock second for each configuration on the
//! 1 m square at the 1 kHz internal step (goal: at least 5000× real time, since a fit runs the
//! model hundreds of times).
//!
//! Criterion measures one whole square per iteration (throughput in internal steps); a short
//! plain timing afterwards prints the real-time factor, with real time (1×) as the baseline, by
//! the wall clock and by the thread's CPU time (the latter less disturbed by a loaded machine).
//! A second case drives omni4 along a user path of 1000 timed twists (a long path file), and
//! prints its factor as a ratio to omni4 on the square (7 moves): near 1 when finding the
//! set-point does not grow with the number of moves.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{Params, Simulator, Trajectory};

/// The real-time factor to reach.
const GOAL: f64 = 5000.0;

/// Moves in the long user path.
const USER_MOVES: usize = 1000;

/// omni4 on a user path file of [`USER_MOVES`] back-to-back timed twists of 0.05 s each.
fn setup_user_path() -> (Simulator, f64, u64) {
    let params = Params::builtin("omni4").expect("built-in parameters load");
    let mut text = String::from("t_s,vx_m_s,vy_m_s,wz_rad_s\n");
    for k in 0..=USER_MOVES {
        let phase = k as f64 * 0.1;
        text.push_str(&format!(
            "{:.3},{:.4},{:.4},{:.4}\n",
            k as f64 * 0.05,
            0.1 + 0.05 * phase.sin(),
            0.05 * phase.cos(),
            0.3 * (0.5 * phase).sin()
        ));
    }
    let trajectory = Trajectory::from_csv(
        &text,
        std::path::Path::new("user-1000.csv"),
        &params.trajectory,
    )
    .expect("generated path parses");
    assert_eq!(trajectory.moves.len(), USER_MOVES);
    let simulated_s = trajectory.duration_s;
    let steps = (simulated_s / params.simulation.step_s).ceil() as u64;
    (
        Simulator::new(&params, &trajectory).expect("omni4 follows any twist"),
        simulated_s,
        steps,
    )
}

/// Simulated seconds per wall second, from the fastest of a few whole runs: the machine is
/// shared, and the fastest run is the one the least disturbed by other work.
fn real_time_factor(sim: &Simulator, simulated_s: f64, runs: u32) -> (f64, f64) {
    let wall_s = (0..runs)
        .map(|_| {
            let start = Instant::now();
            black_box(sim.run().expect("runs"));
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    (simulated_s / wall_s, wall_s)
}

/// This thread's CPU time, s: unlike the wall clock it leaves out the time the run waits for a
/// core behind other work of this machine (not the time the host takes the virtual CPU away,
/// nor what a busy sibling core costs).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux provides.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Simulated seconds per second of this thread's CPU time, from the fastest of a few runs.
fn cpu_time_factor(sim: &Simulator, simulated_s: f64, runs: u32) -> f64 {
    let cpu_s = (0..runs)
        .map(|_| {
            let start = thread_cpu_s();
            black_box(sim.run().expect("runs"));
            thread_cpu_s() - start
        })
        .fold(f64::INFINITY, f64::min);
    simulated_s / cpu_s
}

fn setup(name: &str) -> (Simulator, f64, u64) {
    let params = Params::builtin(name).expect("built-in parameters load");
    let trajectory = Trajectory::square(&params);
    let simulated_s = trajectory.duration_s;
    let steps = (simulated_s / params.simulation.step_s).ceil() as u64;
    (
        Simulator::new(&params, &trajectory).expect("built-in square is feasible"),
        simulated_s,
        steps,
    )
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("square_1khz");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for name in BUILTIN_NAMES {
        let (sim, _, steps) = setup(name);
        group.throughput(Throughput::Elements(steps));
        group.bench_function(name, |b| b.iter(|| black_box(sim.run().expect("runs"))));
    }
    group.finish();

    let mut group = c.benchmark_group("user_path_1khz");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let (user, user_s, user_steps) = setup_user_path();
    group.throughput(Throughput::Elements(user_steps));
    group.bench_function("omni4_1000_moves", |b| {
        b.iter(|| black_box(user.run().expect("runs")))
    });
    group.finish();

    println!(
        "\nreal-time factor at the 1 kHz step (simulated s per wall s; baseline real time = 1x):"
    );
    for name in BUILTIN_NAMES {
        let (sim, simulated_s, _) = setup(name);
        let (factor, wall_s) = real_time_factor(&sim, simulated_s, 9);
        let cpu_factor = cpu_time_factor(&sim, simulated_s, 9);
        let verdict = if factor >= GOAL { "meets" } else { "MISSES" };
        println!("  {name:<9} {simulated_s:6.2} s simulated in {:8.3} ms: {factor:9.0}x ({verdict} the {GOAL}x goal); by CPU time {cpu_factor:6.0}x", wall_s * 1e3);
    }
    let (square, square_s, _) = setup("omni4");
    let (square_factor, _) = real_time_factor(&square, square_s, 5);
    let (user_factor, user_wall_s) = real_time_factor(&user, user_s, 3);
    let verdict = if user_factor >= GOAL {
        "meets"
    } else {
        "MISSES"
    };
    println!(
        "  omni4 on a {USER_MOVES}-move user path: {user_s:6.2} s simulated in {:8.3} ms: {user_factor:9.0}x ({verdict} the {GOAL}x goal), {:.2}x the square's {square_factor:.0}x",
        user_wall_s * 1e3,
        user_factor / square_factor
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
