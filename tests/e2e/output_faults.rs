//! `rig record` against an output it cannot use, and a configuration edited while it runs.
//!
//! The output tests drive a real drive module (the mock module on a pseudo-terminal, served by
//! this test) so that what reached it can be counted: the error names the path, and no
//! `COMMAND` (nothing that could turn a motor) was ever sent.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Output;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::reader::{self, End};
use rig_daq::sample::{Quantity, Topic};
use rig_drivers::mock::module::serve::{serve_serial, Pty, ServeStats};
use rig_drivers::mock::module::{MockModule, ModuleConfig};

use super::util::{parse_summary, rig};

/// A mock module on a PTY of its own, until [`Module::finish`].
struct Module {
    path: String,
    stop: Arc<AtomicBool>,
    thread: JoinHandle<ServeStats>,
}

impl Module {
    fn start() -> Module {
        let mut pty = Pty::open().expect("a pseudo-terminal");
        let path = pty.path.clone();
        // Another user (below) must be able to open it too.
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666)).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || {
                let clock = Clock::monotonic();
                let mut module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
                serve_serial(&mut module, &mut pty.master, &clock, &stop).unwrap()
            })
        };
        Module { path, stop, thread }
    }

    fn finish(self) -> ServeStats {
        self.stop.store(true, Ordering::Release);
        self.thread.join().unwrap()
    }
}

/// `rig record` of a one-module rig on `port` into `out`, as an unprivileged user when this
/// test runs as root (root writes in a read-only folder anyway). `dir` holds the config and
/// must be readable by that user.
fn record_into(dir: &Path, port: &str, out: &Path) -> Output {
    let config = dir.join("rig.toml");
    std::fs::write(
        &config,
        format!(
            "[rig]\nperiod_ms = 5\nsupply_v = 12\n[command]\nprofile = \"constant\"\nduty = 0.3\n\
             [[module]]\nname = \"m1\"\nkind = \"serial\"\nid = 1\nport = \"{port}\"\n\
             [[wheel]]\nn = 1\nmodule = \"m1\"\ncurrent = {{ source = \"module\" }}\n"
        ),
    )
    .unwrap();
    let rig_args = [
        "record".as_ref(),
        "--config".as_ref(),
        config.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--duration".as_ref(),
        "1s".as_ref(),
        "--no-stream".as_ref(),
        "--no-realtime".as_ref(),
    ];
    let as_root = std::fs::metadata("/proc/self")
        .map(|m| std::os::unix::fs::MetadataExt::uid(&m) == 0)
        .unwrap_or(false);
    let mut cmd = if as_root {
        let mut c = std::process::Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
            .arg(env!("CARGO_BIN_EXE_rig"));
        c.env_remove("RIG_LOG");
        c
    } else {
        rig()
    };
    cmd.args(rig_args).output().expect("rig runs")
}

fn world_readable(dir: &Path) {
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
}

#[test]
fn a_read_only_output_folder_is_named_in_the_error_before_any_command_is_sent() {
    let dir = tempfile::tempdir().unwrap();
    world_readable(dir.path());
    let out = dir.path().join("read-only");
    std::fs::create_dir(&out).unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o555)).unwrap();
    let module = Module::start();
    let run = record_into(dir.path(), &module.path, &out);
    let stats = module.finish();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "cannot write in {}: permission denied",
            out.display()
        )),
        "{stderr}"
    );
    // The module was opened (IDENTIFY answered) but never commanded.
    assert!(stats.frames_received >= 1, "{stats:?}");
    assert_eq!(stats.commands_received, 0, "{stats:?}");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
}

#[test]
fn an_output_path_that_is_a_file_is_named_in_the_error_before_any_command_is_sent() {
    let dir = tempfile::tempdir().unwrap();
    world_readable(dir.path());
    let file = dir.path().join("not-a-folder");
    std::fs::write(&file, b"keep me").unwrap();
    for out in [file.clone(), file.join("below")] {
        let module = Module::start();
        let run = record_into(dir.path(), &module.path, &out);
        let stats = module.finish();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("{} is a file, not a folder", file.display()))
                && stderr.contains(&format!("{}", out.display()))
                && stderr.contains("give --out a folder"),
            "{stderr}"
        );
        // Refused before the rig was opened at all: not even an IDENTIFY.
        assert_eq!(stats.frames_received, 0, "{out:?}: {stats:?}");
        assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    }
}

/// The configuration is read once, at the start: an edit while the run goes on changes
/// neither the commands nor the file's attached `rig.toml`, in every file of a rotated run.
#[test]
fn a_config_edited_during_the_run_changes_nothing_in_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("rig.toml");
    let original = "[rig]\nname = \"before the edit\"\nperiod_ms = 5\nsupply_v = 12\n\
                    [command]\nprofile = \"constant\"\nduty = 0.3\n\
                    [[module]]\nname = \"m1\"\nkind = \"mock\"\nid = 1\n\
                    [[wheel]]\nn = 1\nmodule = \"m1\"\ncurrent = { source = \"module\" }\n"
        .to_string();
    std::fs::write(&config, &original).unwrap();
    let out = dir.path().join("out");
    let child = rig()
        .arg("record")
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--duration", "3s", "--rotate-every", "1s", "--no-stream"])
        .args(["--no-realtime"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the first file exists, the run is under way: edit the command and a wheel.
    assert!(super::util::wait_until(Duration::from_secs(10), || {
        std::fs::read_dir(&out).is_ok_and(|mut d| d.next().is_some())
    }));
    let edited = original
        .replace("duty = 0.3", "duty = 0.9")
        .replace("before the edit", "after the edit");
    assert_ne!(edited, original);
    std::fs::write(&config, &edited).unwrap();
    let run = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    parse_summary(&stdout);
    let mut files: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    for f in &files {
        let rec = reader::read(f).unwrap();
        assert_eq!(rec.end, End::Finished);
        assert_eq!(
            rec.attachment("rig.toml"),
            Some(original.as_bytes()),
            "{f:?}"
        );
        let commands: Vec<f64> = rec
            .samples_of(Topic::new(1, Quantity::Command))
            .map(|s| s.value)
            .collect();
        assert!(!commands.is_empty(), "{f:?}");
        assert!(commands.iter().all(|&d| d == 0.3), "{f:?}: {commands:?}");
    }
}
