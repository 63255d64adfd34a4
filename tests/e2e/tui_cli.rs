//! `rig tui --mock` in a real terminal: tmux runs it in a pane; the test sends keys, captures the
//! pane and asserts what a person sees (charts with data, a mark acknowledged and then read
//! back from the file, stop-all acknowledged and every later command zero, the terminal restored
//! after quit and after SIGTERM). Skipped without tmux unless `RIG_TMUX_REQUIRED` is set.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use rig_daq::reader::{self, End};
use rig_daq::sample::Quantity;

use crate::util::wait_until;

/// A tmux server of the test's own (its socket name), killed when dropped.
struct Tmux {
    name: String,
}

impl Tmux {
    /// A server running `command` in a 120×32 pane, or `None` (skip) without tmux.
    fn start(name: &str, command: &str) -> Option<Tmux> {
        if Command::new("tmux").arg("-V").output().is_err() {
            assert!(
                std::env::var_os("RIG_TMUX_REQUIRED").is_none(),
                "RIG_TMUX_REQUIRED is set but tmux is not installed"
            );
            eprintln!("skipped: tmux is not installed (scripts/setup-debian.sh installs it)");
            return None;
        }
        let t = Tmux {
            name: format!("{name}-{}", std::process::id()),
        };
        let ok = t
            .cmd(&[
                "new-session",
                "-d",
                "-s",
                "rig",
                "-x",
                "120",
                "-y",
                "32",
                command,
            ])
            .status()
            .unwrap()
            .success();
        assert!(ok, "tmux new-session failed");
        Some(t)
    }

    fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new("tmux");
        c.args(["-L", &self.name, "-f", "/dev/null"]).args(args);
        c
    }

    fn keys(&self, keys: &str) {
        assert!(self
            .cmd(&["send-keys", "-t", "rig", keys])
            .status()
            .unwrap()
            .success());
    }

    /// The pane as a person sees it now.
    fn capture(&self) -> String {
        let out = self
            .cmd(&["capture-pane", "-p", "-t", "rig"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Wait until the pane shows `text`; the pane on failure.
    fn wait_for(&self, text: &str, timeout_s: u64) -> String {
        let mut last = String::new();
        let found = wait_until(Duration::from_secs(timeout_s), || {
            last = self.capture();
            last.contains(text)
        });
        assert!(found, "the pane never showed {text:?}; it shows:\n{last}");
        last
    }

    /// The pid of the pane's first process (the shell running the command).
    fn pane_pid(&self) -> u32 {
        let out = self
            .cmd(&["display", "-p", "-t", "rig", "#{pane_pid}"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd(&["kill-server"]).status();
    }
}

/// The command a pane runs: `rig tui --mock` in `dir`, then its exit code and the terminal's
/// modes once it has gone (raw mode would show `-icanon -echo`).
fn pane_command(dir: &Path) -> String {
    format!(
        "env -u RIG_LOG XDG_RUNTIME_DIR={d}/run {rig} tui --mock --out {d}/out --no-realtime; \
         echo RIG-EXITED $?; stty -a | tr ' ' '\\n' | grep -x -e icanon -e -icanon -e echo -e -echo | tr '\\n' ' '; \
         echo; sleep 120",
        d = dir.display(),
        rig = env!("CARGO_BIN_EXE_rig"),
    )
}

fn run_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("run")).unwrap();
    // The stream's folder must be private.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(
        dir.path().join("run"),
        std::fs::Permissions::from_mode(0o700),
    )
    .unwrap();
    dir
}

/// The number after `prefix` in `text`.
fn number_after(text: &str, prefix: &str) -> u64 {
    let rest = &text[text
        .find(prefix)
        .unwrap_or_else(|| panic!("no {prefix:?} in\n{text}"))
        + prefix.len()..];
    rest.split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// The `rig-*.mcap` recordings in `dir`.
fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

/// The measured current in the wheel table's row of wheel `n`.
fn table_current(pane: &str, n: u32) -> f64 {
    table_cell(pane, n, 1)
}

/// Column `col` of wheel `n`'s row of the table (1 last A, 2 mean A, 3 peak A).
fn table_cell(pane: &str, n: u32, col: usize) -> f64 {
    let row = pane
        .lines()
        .find(|l| l.starts_with(&format!("│{n}     ")))
        .unwrap_or_else(|| panic!("no table row of wheel {n} in\n{pane}"));
    row.trim_start_matches('│')
        .split_whitespace()
        .nth(col)
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn the_mock_rig_at_the_terminal_records_marks_and_stops() {
    let dir = run_dir();
    let Some(tmux) = Tmux::start("rig-tui", &pane_command(dir.path())) else {
        return;
    };
    tmux.wait_for("rig tui · mock diff2", 60);
    tmux.wait_for("r starts a recording", 10);
    tmux.keys("r");
    tmux.wait_for("● REC ", 10);
    tmux.keys("d");
    tmux.wait_for("driving the [command] profile from tick", 10);
    // A second of driving: both charts have data and the table shows the wheels' current.
    std::thread::sleep(Duration::from_millis(1500));
    let pane = tmux.capture();
    let braille_per_row = |row: &str, half: usize| {
        let chars: Vec<char> = row.chars().collect();
        let (a, b) = chars.split_at(chars.len() / 2);
        [a, b][half]
            .iter()
            .filter(|c| ('\u{2801}'..='\u{28ff}').contains(*c))
            .count()
    };
    for half in 0..2 {
        let dots: usize = pane.lines().map(|l| braille_per_row(l, half)).sum();
        assert!(
            dots > 10,
            "chart {} has {dots} braille cells:\n{pane}",
            half + 1
        );
    }
    for n in 1..=2 {
        let a = table_current(&pane, n);
        // 0.4 duty on the mock robot: a few hundred mA, either way round.
        assert!(a.abs() > 0.05 && a.abs() < 2.0, "wheel {n}: {a} A\n{pane}");
    }
    tmux.keys("m");
    let pane = tmux.wait_for("mark 1 written at tick ", 10);
    let mark_tick = number_after(&pane, "mark 1 written at tick ");
    tmux.keys("Escape");
    let pane = tmux.wait_for("STOP ALL: every motor commanded to stop at tick ", 10);
    // The acknowledgement, on the message line.
    let stop_tick = number_after(&pane, "STOP ALL: every motor commanded to stop at tick ");
    // The header follows with the tick loop's next status, a redraw or two later.
    let pane = tmux.wait_for("motors stopped", 10);
    assert!(
        pane.lines().next().unwrap().contains("motors stopped"),
        "{pane}"
    );
    assert!(stop_tick > mark_tick);
    std::thread::sleep(Duration::from_millis(300));
    tmux.keys("q");
    let pane = tmux.wait_for("RIG-EXITED", 30);
    // The main screen is back, with the summary; raw mode is off.
    assert!(pane.contains("RIG-EXITED 0"), "{pane}");
    assert!(
        pane.contains("rig tui: stopped: stop requested; recorded "),
        "{pane}"
    );
    assert!(!pane.contains("wheel 1 current"), "{pane}");
    let modes = tmux.wait_for("icanon", 5);
    assert!(
        modes.contains("icanon echo") && !modes.contains("-icanon"),
        "{modes}"
    );

    // The file, finished, with the mark at its tick and nothing but stops after STOP ALL.
    let files = recordings(&dir.path().join("out"));
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = reader::read(&files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    let marks: Vec<_> = rec.events.iter().filter(|e| e.kind == "mark").collect();
    assert_eq!(marks.len(), 1, "{:?}", rec.events);
    assert_eq!(
        (marks[0].tick, marks[0].text.as_str()),
        (mark_tick, "mark 1")
    );
    let stop = rec
        .events
        .iter()
        .find(|e| e.kind == "stop" && e.text.contains("from the terminal"))
        .unwrap_or_else(|| panic!("no stop event in {:?}", rec.events));
    assert_eq!(stop.tick, stop_tick);
    let commands: Vec<_> = rec
        .samples
        .iter()
        .filter(|s| s.topic.quantity == Quantity::Command)
        .collect();
    assert!(commands
        .iter()
        .any(|s| s.tick < stop_tick && s.value.abs() > 0.1));
    let after: Vec<_> = commands.iter().filter(|s| s.tick >= stop_tick).collect();
    assert!(!after.is_empty());
    assert!(
        after.iter().all(|s| s.value == 0.0),
        "a command after STOP ALL: {after:?}"
    );
}

#[test]
fn sigterm_restores_the_terminal_and_finishes_the_recording() {
    let dir = run_dir();
    let Some(tmux) = Tmux::start("rig-tui-term", &pane_command(dir.path())) else {
        return;
    };
    tmux.wait_for("r starts a recording", 60);
    tmux.keys("r");
    tmux.wait_for("● REC ", 10);
    std::thread::sleep(Duration::from_millis(500));
    let shell = tmux.pane_pid();
    let children = std::fs::read_to_string(format!("/proc/{shell}/task/{shell}/children")).unwrap();
    let pid: i32 = children.split_whitespace().next().unwrap().parse().unwrap();
    // SAFETY: kill(2) on the rig process this test started, with a valid signal.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let pane = tmux.wait_for("RIG-EXITED", 30);
    assert!(
        pane.contains("RIG-EXITED 0") && pane.contains("signal 15"),
        "{pane}"
    );
    let modes = tmux.wait_for("icanon", 5);
    assert!(
        modes.contains("icanon echo") && !modes.contains("-icanon"),
        "{modes}"
    );
    let files = recordings(&dir.path().join("out"));
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = reader::read(&files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert!(rec.samples.len() > 100);
}

#[test]
fn attach_watches_a_running_recording_read_only() {
    let dir = run_dir();
    let socket = dir.path().join("run").join("rig").join("record.sock");
    let mut record = crate::util::rig()
        .args(["record", "--no-realtime", "--config"])
        .arg(crate::util::repo("configs/mock-diff2.toml"))
        .arg("--out")
        .arg(dir.path().join("rec"))
        .arg("--socket")
        .arg(&socket)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    assert!(
        wait_until(Duration::from_secs(30), || socket.exists()),
        "no stream socket"
    );
    let command = format!(
        "{rig} tui --attach --socket {s}; echo RIG-EXITED $?; sleep 120",
        rig = env!("CARGO_BIN_EXE_rig"),
        s = socket.display()
    );
    let Some(tmux) = Tmux::start("rig-tui-attach", &command) else {
        let _ = record.kill();
        let _ = record.wait();
        return;
    };
    let pane = tmux.wait_for("· watching ", 30);
    assert!(
        pane.contains(&format!("watching {}", &socket.display().to_string()[..16])),
        "{pane}"
    );
    tmux.wait_for("● REC ", 10);
    // The recording drives its profile: currents reach the table (its mean, since one noisy
    // sample of a wheel cruising at ~0.1 A can read below any threshold).
    std::thread::sleep(Duration::from_millis(1500));
    let pane = tmux.capture();
    assert!(table_cell(&pane, 1, 2).abs() > 0.05, "{pane}");
    // The energy so far is the recording's own (12 V × ~0.1 A × > 2 s), not the snapshots'.
    assert!(table_cell(&pane, 1, 4) > 1.0, "{pane}");
    // The stream carries each module's link: its row in the links pane, frames counted.
    for module in ["m1", "m2"] {
        let row = pane
            .lines()
            .find(|l| l.contains(&format!("││{module} ")))
            .unwrap_or_else(|| panic!("no link row of {module} in\n{pane}"));
        let frames_per_s: f64 = row
            .split("││")
            .nth(1)
            .and_then(|r| r.split_whitespace().nth(1))
            .and_then(|f| f.parse().ok())
            .unwrap_or_else(|| panic!("no frames/s in {row:?}"));
        assert!(frames_per_s > 100.0, "{row}");
    }
    // The rig's keys are refused, the screen's own still work.
    tmux.keys("s");
    tmux.wait_for("watching read-only", 5);
    tmux.keys("q");
    let pane = tmux.wait_for("RIG-EXITED", 30);
    assert!(pane.contains("RIG-EXITED 0"), "{pane}");
    // The recording went on regardless, and stops as it always does.
    assert!(
        record.try_wait().unwrap().is_none(),
        "the watched recording stopped"
    );
    crate::util::sigterm(&record);
    let status = crate::util::wait_with_timeout(&mut record, Duration::from_secs(30));
    assert!(status.success());
}
