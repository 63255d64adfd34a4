//! The whole tick on the real clock, four ways of waiting interleaved in one run.
//!
//! One [`TickLoop`] of 4 mock drive modules (commands, polls, hand-off to the recorder thread,
//! a file) runs blocks of `RIG_BLOCK` ticks (default 500) for each method in turn, `RIG_ROUNDS`
//! rounds (default 8: 16 000 ticks, 80 s): the adaptive spin, today's fixed 200 µs spin, plain
//! sleep to the deadline, and a tokio timer (`tokio::time::sleep_until` on a current-thread
//! runtime, the timer behind `tokio::time::interval`). This machine's timing noise comes in bursts;
//! short alternating blocks make a burst hit every method.
//!
//! Per method: the wake-up's lateness behind the absolute deadline (p50/p99/max), the tick's
//! end behind the deadline (wake-up + commands + polls + hand-off), missed ticks, and the CPU:
//! the tick thread's CPU time per tick (`CLOCK_THREAD_CPUTIME_ID`, spin included) and the time
//! spun. Ratios against the tokio timer and plain sleep, measured in the same run.
//!
//! The tick thread asks for `SCHED_FIFO` + `mlockall` as `rig record` does (`RIG_REALTIME=0`:
//! not). Run with `cargo bench -p rig-daq --bench tick`.

use std::path::Path;
use std::time::Duration;

use hdrhistogram::Histogram;
use rig_clock::Clock;
use rig_daq::command::ProfileCommander;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{open_rig, RecordOptions, TickLoop, TickOutcome};
use rig_daq::scheduler::{thread_cpu_time, OsSleeper, Sleeper, Wait};

const CONFIG: &str = r#"[rig]
name = "tick bench"
configuration = "omni4"
period_ms = 5
supply_v = 12.0
[command]
profile = "constant"
duty = 0.3
[[module]]
name = "m1"
kind = "mock"
id = 1
[[module]]
name = "m2"
kind = "mock"
id = 2
[[module]]
name = "m3"
kind = "mock"
id = 3
[[module]]
name = "m4"
kind = "mock"
id = 4
[[wheel]]
n = 1
module = "m1"
current = { source = "module" }
[[wheel]]
n = 2
module = "m2"
current = { source = "module" }
[[wheel]]
n = 3
module = "m3"
current = { source = "module" }
[[wheel]]
n = 4
module = "m4"
current = { source = "module" }
"#;

/// Sleeps on a tokio current-thread runtime's timer (1 ms resolution).
#[derive(Debug)]
struct TokioSleeper(tokio::runtime::Runtime);

impl Sleeper for TokioSleeper {
    fn sleep_until(&mut self, clock: &Clock, t: Duration) {
        if let Some(at) = clock.to_instant(t) {
            // The timer is made inside the runtime, which owns the timer wheel.
            let at = tokio::time::Instant::from_std(at);
            self.0
                .block_on(async { tokio::time::sleep_until(at).await });
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Method {
    Adaptive,
    Fixed200,
    Sleep,
    Tokio,
}

impl Method {
    const ALL: [Method; 4] = [
        Method::Adaptive,
        Method::Fixed200,
        Method::Sleep,
        Method::Tokio,
    ];

    fn name(self) -> &'static str {
        match self {
            Method::Adaptive => "adaptive spin",
            Method::Fixed200 => "fixed 200 µs spin",
            Method::Sleep => "plain sleep",
            Method::Tokio => "tokio timer",
        }
    }
}

struct Figures {
    wake_ns: Histogram<u64>,
    end_ns: Histogram<u64>,
    ticks: u64,
    missed: u64,
    spin: Duration,
    cpu: Duration,
}

fn histogram() -> Histogram<u64> {
    // 1 ns .. 60 s at 3 significant digits cannot fail to build.
    Histogram::new_with_bounds(1, 60_000_000_000, 3).unwrap()
}

fn env(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn main() {
    let block = env("RIG_BLOCK", 500);
    let rounds = env("RIG_ROUNDS", 8);
    let realtime = env("RIG_REALTIME", 1) != 0;
    let config = RigConfig::parse(CONFIG, Path::new("tick-bench.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::monotonic();
    let rig = open_rig(&config, clock.clone()).unwrap();
    let mut commander = ProfileCommander::new(config.command.clone()).unwrap();
    let mut run = TickLoop::open(
        &config,
        rig,
        RecordOptions {
            out_dir: Some(dir.path().to_path_buf()),
            file_name: Some("bench.mcap".into()),
            stream: false,
            realtime,
            ..RecordOptions::default()
        },
    )
    .unwrap();
    let adaptive = Wait::default();
    println!(
        "tick bench: 4 mock modules, {} ms ticks, {rounds} rounds of {block}-tick blocks per \
         method, realtime asked: {realtime}; load average {}",
        config.period.as_millis(),
        load_average()
    );
    println!("adaptive: {adaptive}");
    let mut figures: Vec<Figures> = Method::ALL
        .iter()
        .map(|_| Figures {
            wake_ns: histogram(),
            end_ns: histogram(),
            ticks: 0,
            missed: 0,
            spin: Duration::ZERO,
            cpu: Duration::ZERO,
        })
        .collect();
    // One untimed block first: the mock modules answer, the adaptive spin warms up.
    run.scheduler_mut().set_wait(adaptive);
    for _ in 0..block {
        assert_eq!(run.tick(&mut commander), TickOutcome::Continue);
    }
    for _ in 0..rounds {
        for (m, f) in Method::ALL.iter().zip(figures.iter_mut()) {
            let s = run.scheduler_mut();
            match m {
                Method::Adaptive => s.set_wait(adaptive),
                Method::Fixed200 => s.set_wait(Wait::FixedSpin(Duration::from_micros(200))),
                Method::Sleep | Method::Tokio => s.set_wait(Wait::Sleep),
            }
            if *m == Method::Tokio {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_time()
                    .build()
                    .unwrap();
                s.set_sleeper(Box::new(TokioSleeper(rt)));
            } else {
                s.set_sleeper(Box::new(OsSleeper));
            }
            let cpu0 = thread_cpu_time().unwrap_or_default();
            for _ in 0..block {
                assert_eq!(run.tick(&mut commander), TickOutcome::Continue);
                let end = clock.now();
                let s = run.scheduler();
                let Some(t) = s.last_tick() else { continue };
                f.wake_ns.saturating_record(t.lateness.as_nanos() as u64);
                f.end_ns
                    .saturating_record(end.saturating_sub(t.deadline).as_nanos() as u64);
                f.ticks += 1;
                f.missed += t.missed_before;
                f.spin += s.last_spin();
            }
            f.cpu += thread_cpu_time().unwrap_or_default().saturating_sub(cpu0);
        }
    }
    let summary = run.finish().unwrap();
    println!(
        "{:<18} {:>7} {:>9} {:>9} {:>9} {:>11} {:>7} {:>10} {:>10} {:>7}",
        "method",
        "ticks",
        "p50 µs",
        "p99 µs",
        "max µs",
        "end p99 µs",
        "missed",
        "CPU µs/t",
        "spin µs/t",
        "CPU %"
    );
    let per_tick = |d: Duration, f: &Figures| d.as_secs_f64() * 1e6 / f.ticks.max(1) as f64;
    for (m, f) in Method::ALL.iter().zip(&figures) {
        let cpu = per_tick(f.cpu, f);
        println!(
            "{:<18} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>11.1} {:>7} {:>10.1} {:>10.1} {:>7.1}",
            m.name(),
            f.ticks,
            us(f.wake_ns.value_at_quantile(0.5)),
            us(f.wake_ns.value_at_quantile(0.99)),
            us(f.wake_ns.max()),
            us(f.end_ns.value_at_quantile(0.99)),
            f.missed,
            cpu,
            per_tick(f.spin, f),
            100.0 * cpu / (config.period.as_secs_f64() * 1e6),
        );
    }
    let p99 = |i: usize| figures[i].wake_ns.value_at_quantile(0.99).max(1) as f64;
    let end99 = |i: usize| figures[i].end_ns.value_at_quantile(0.99).max(1) as f64;
    let cpu = |i: usize| figures[i].cpu.as_secs_f64() / figures[i].ticks.max(1) as f64;
    for (i, m) in Method::ALL.iter().enumerate().take(3) {
        println!(
            "{:<18} p99 {:.3}x tokio, {:.3}x plain sleep; end p99 {:.3}x tokio; CPU {:.2}x plain sleep",
            m.name(),
            p99(i) / p99(3),
            p99(i) / p99(2),
            end99(i) / end99(3),
            cpu(i) / cpu(2),
        );
    }
    println!(
        "goal: adaptive p99 <= 100 µs and <= 0.1x tokio: {:.1} µs, {:.3}x",
        p99(0) / 1e3,
        p99(0) / p99(3)
    );
    println!("load average at the end {}", load_average());
    println!("recording: {summary}");
}
