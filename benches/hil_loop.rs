//! The HIL loop against `rig record`: tick lateness on the real clock with 4 mock drive modules on
//! pseudo-terminals (each `rig mock module` a process of its own, at 1 Mbaud), `rig hil run`
//! replaying a CSV of speed commands against `rig record` driving the config's constant duty on
//! the same four modules, in alternating blocks of the same run (this machine's noise comes in
//! bursts, so a burst hits both). Both run rig's one tick loop; the HIL run adds the replay (a
//! row per tick, simulated currents, stop-on-fault checks), so it should be no slower.
//!
//! The figures come from each recording's closing `/daq/timing` record (the whole run's
//! histogram): lateness p99 and max, missed ticks and the tick's work p99. Then the wall time of
//! `rig demo` (all five configurations in virtual time), `RIG_DEMO_RUNS` times. And how tick for
//! tick each HIL run was (`/wheel/<n>/applied` against the sample's tick): a share of a timing
//! figure, so it is measured here rather than bounded in `tests/e2e/hil_lockstep.rs`.
//!
//! `RIG_BLOCKS` (default 4) pairs of `RIG_BLOCK_S` (default 6) seconds.
//! `cargo bench --bench hil_loop`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rig_daq::reader::{self, Recording};
use rig_daq::recorder::schema::TimingRecord;
use rig_daq::sample::{Quantity, Topic};

const RIG: &str = env!("CARGO_BIN_EXE_rig");
const BAUD: u32 = 1_000_000;
const MODULES: usize = 4;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A mock module on a PTY, in a process of its own.
struct PtyModule {
    child: Child,
    path: String,
}

impl PtyModule {
    fn start(id: usize) -> PtyModule {
        let mut child = Command::new(RIG)
            .args(["mock", "module", "--pty", "--id", &id.to_string()])
            .args(["--baud", &BAUD.to_string()])
            .args(["--sample-after-command-us", "2500", "--seconds", "3600"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("rig mock module");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("the module's port");
        let path = line.trim().to_string();
        assert!(
            path.starts_with("/dev/"),
            "mock module {id} printed {line:?}"
        );
        PtyModule { child, path }
    }
}

impl Drop for PtyModule {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A diff4 rig of the four serial modules; `rig record` drives a constant duty on it.
fn config(dir: &Path, ports: &[String]) -> PathBuf {
    let mut toml = format!(
        "[rig]\nname = \"pty diff4\"\nconfiguration = \"diff4\"\nperiod_ms = 5\nsupply_v = 12.0\n\
         output_dir = \"{}\"\n[command]\nprofile = \"constant\"\nduty = 0.3\n",
        dir.display()
    );
    for (i, port) in ports.iter().enumerate() {
        let n = i + 1;
        toml += &format!(
            "[[module]]\nname = \"m{n}\"\nkind = \"serial\"\nid = {n}\nport = \"{port}\"\n\
             baud = {BAUD}\n[[wheel]]\nn = {n}\nmodule = \"m{n}\"\n\
             current = {{ source = \"module\", channel = 0 }}\n"
        );
    }
    let path = dir.join("rig.toml");
    std::fs::write(&path, toml).expect("config");
    path
}

/// `seconds` of speed commands for four wheels, every row another value.
fn commands_csv(dir: &Path, seconds: f64) -> PathBuf {
    let mut csv = String::from("time_s,wheel1_rad_s,wheel2_rad_s,wheel3_rad_s,wheel4_rad_s\n");
    let rows = (seconds / 0.005).round() as usize;
    for i in 0..=rows {
        let t = i as f64 * 0.005;
        let w = 3.0 * (std::f64::consts::PI * t / seconds).sin() + 0.001 * (i % 7) as f64;
        csv += &format!("{t:.3},{w:.3},{w:.3},{:.3},{:.3}\n", -w, -w);
    }
    let path = dir.join("commands.csv");
    std::fs::write(&path, csv).expect("csv");
    path
}

/// The recording a run's summary line names (`...; file PATH`).
fn file_of(stdout: &str) -> PathBuf {
    let line = stdout
        .lines()
        .find(|l| l.contains("; file "))
        .unwrap_or_else(|| panic!("no summary line in {stdout}"));
    line.rsplit("; file ")
        .next()
        .unwrap_or_default()
        .trim()
        .into()
}

/// Run `cmd` to its end; the recording it names, read back and removed.
fn recording_of(mut cmd: Command) -> Recording {
    let out = cmd.output().expect("rig");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = file_of(&stdout);
    let rec = reader::read(&file).expect("the recording");
    let _ = std::fs::remove_file(&file);
    rec
}

/// The closing `/daq/timing` record (the whole run's histogram).
fn timing(rec: &Recording) -> TimingRecord {
    rec.timing.last().cloned().expect("a /daq/timing record")
}

/// How tick-for-tick a HIL run was, over every wheel: samples stamped the tick after the
/// command they report (the fixed pipeline offset of a module sampling half a period after
/// its command), and commands sent that no sample reported (the next one reached the module
/// before it sampled).
#[derive(Default, Clone, Copy)]
struct Lockstep {
    samples: usize,
    at_offset: usize,
    sent: usize,
    unreported: usize,
}

fn lockstep(rec: &Recording) -> Lockstep {
    let mut l = Lockstep::default();
    for wheel in 1..=MODULES as u8 {
        let sent: Vec<u64> = rec
            .samples_of(Topic::new(wheel, Quantity::Command))
            .map(|s| s.tick)
            .collect();
        let mut reported = std::collections::BTreeSet::new();
        let mut last = 0;
        for a in rec.samples_of(Topic::new(wheel, Quantity::Applied)) {
            let k = a.value as u64;
            l.samples += 1;
            l.at_offset += usize::from(a.tick == k + 1);
            reported.insert(k);
            last = last.max(k);
        }
        l.sent += sent.iter().filter(|&&t| t <= last).count();
        l.unreported += sent
            .iter()
            .filter(|&&t| t <= last && !reported.contains(&t))
            .count();
    }
    l
}

fn hil_block(config: &Path, csv: &Path, out: &Path) -> (TimingRecord, Lockstep) {
    let mut c = Command::new(RIG);
    c.args(["hil", "run", "--no-analyze", "--config"])
        .arg(config)
        .arg("--sim")
        .arg(csv)
        .arg("--out")
        .arg(out)
        .env("XDG_RUNTIME_DIR", out);
    let rec = recording_of(c);
    (timing(&rec), lockstep(&rec))
}

fn record_block(config: &Path, seconds: u64, out: &Path) -> TimingRecord {
    let mut c = Command::new(RIG);
    c.args(["record", "--config"])
        .arg(config)
        .args(["--duration", &format!("{seconds}s"), "--out"])
        .arg(out)
        .env("XDG_RUNTIME_DIR", out);
    timing(&recording_of(c))
}

fn line(name: &str, t: &TimingRecord) -> String {
    format!(
        "{name}: lateness p99 {:.0} µs, max {:.0} µs, {} missed of {} ticks, work p99 {:.0} µs",
        t.lateness_p99_us, t.lateness_max_us, t.missed, t.ticks, t.work_p99_us
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let blocks = env_or("RIG_BLOCKS", 4);
    let seconds = env_or("RIG_BLOCK_S", 6);
    let demo_runs = env_or("RIG_DEMO_RUNS", 3);
    let dir = tempfile::tempdir().expect("tempdir");
    let modules: Vec<PtyModule> = (1..=MODULES).map(PtyModule::start).collect();
    let ports: Vec<String> = modules.iter().map(|m| m.path.clone()).collect();
    let config = config(dir.path(), &ports);
    let csv = commands_csv(dir.path(), seconds as f64);
    let out = dir.path().join("out");
    std::fs::create_dir(&out).expect("out");
    let (mut hil, mut rec, mut steps) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..blocks {
        // Alternate which goes first, so a slow stretch does not always hit the same one.
        let (h, l) = if k % 2 == 0 {
            let h = hil_block(&config, &csv, &out);
            rec.push(record_block(&config, seconds, &out));
            h
        } else {
            rec.push(record_block(&config, seconds, &out));
            hil_block(&config, &csv, &out)
        };
        hil.push(h);
        steps.push(l);
        let (h, r) = (hil.last().unwrap(), rec.last().unwrap());
        println!(
            "block {k}: {} | {} | lockstep: {} of {} samples at the fixed offset, {} of {} \
             commands reported by no sample",
            line("rig hil run", h),
            line("rig record", r),
            l.at_offset,
            l.samples,
            l.unreported,
            l.sent
        );
    }
    let p99 = |v: &[TimingRecord]| median(v.iter().map(|t| t.lateness_p99_us).collect());
    let work = |v: &[TimingRecord]| median(v.iter().map(|t| t.work_p99_us).collect());
    let missed = |v: &[TimingRecord]| v.iter().map(|t| t.missed).sum::<u64>();
    let ratios: Vec<f64> = hil
        .iter()
        .zip(&rec)
        .map(|(h, r)| h.lateness_p99_us / r.lateness_p99_us.max(1.0))
        .collect();
    println!(
        "rig hil run, {MODULES} PTY modules at 1 Mbaud: tick lateness p99 {:.0} µs (median of \
         {blocks} blocks of {seconds} s), work p99 {:.0} µs, {} ticks missed in all",
        p99(&hil),
        work(&hil),
        missed(&hil)
    );
    println!(
        "rig record, the same modules: p99 {:.0} µs, work p99 {:.0} µs, {} missed",
        p99(&rec),
        work(&rec),
        missed(&rec)
    );
    println!(
        "ratio HIL / record, lateness p99: median {:.2}x (per block: {})",
        median(ratios.clone()),
        ratios
            .iter()
            .map(|r| format!("{r:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let all = steps.iter().fold(Lockstep::default(), |a, l| Lockstep {
        samples: a.samples + l.samples,
        at_offset: a.at_offset + l.at_offset,
        sent: a.sent + l.sent,
        unreported: a.unreported + l.unreported,
    });
    println!(
        "lockstep, {MODULES} wheels: {:.1} % of {} samples stamped the tick after the command \
         they report, {:.2} % of {} commands reported by no sample",
        100.0 * all.at_offset as f64 / all.samples.max(1) as f64,
        all.samples,
        100.0 * all.unreported as f64 / all.sent.max(1) as f64,
        all.sent
    );
    drop(modules);
    let mut walls = Vec::new();
    for _ in 0..demo_runs {
        let demo_out = dir.path().join("demo");
        let t0 = Instant::now();
        let status = Command::new(RIG)
            .arg("demo")
            .arg("--out")
            .arg(&demo_out)
            .stdout(Stdio::null())
            .status()
            .expect("rig demo");
        walls.push(t0.elapsed().as_secs_f64());
        assert!(status.success());
        let _ = std::fs::remove_dir_all(&demo_out);
    }
    let wall = Duration::from_secs_f64(median(walls.clone()));
    println!(
        "rig demo (five configurations, virtual time): wall {:.2} s median of {demo_runs} (runs: {})",
        wall.as_secs_f64(),
        walls
            .iter()
            .map(|w| format!("{w:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}
