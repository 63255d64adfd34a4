//! `rig recover`: rewrite what is complete in an unfinished recording into a finished file.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rig_daq::reader::End;

/// Arguments of `rig recover`.
#[derive(Debug, PartialEq, Eq, clap::Args)]
pub struct Args {
    /// The unfinished (or damaged) MCAP file; it is only read.
    pub file: PathBuf,
    /// Where to write the finished file, or a folder to write it in [default: FILE with
    /// `.recovered.mcap`].
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Run `rig recover`.
///
/// Exits non-zero, writing nothing, for a file with nothing to salvage (empty, shorter than the
/// MCAP magic, not MCAP, or the header alone).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let output = match &args.output {
        // A folder: the default name, in it.
        Some(dir) if dir.is_dir() => dir.join(
            rig_daq::recover::default_output(&args.file)
                .file_name()
                .unwrap_or_else(|| "recording.recovered.mcap".as_ref()),
        ),
        Some(file) => file.clone(),
        None => rig_daq::recover::default_output(&args.file),
    };
    if output.exists() {
        // recover never overwrites: the existing file may be the only good copy.
        anyhow::bail!(
            "{} already exists (from an earlier recovery?); remove it or name another with -o",
            output.display()
        );
    }
    let report = rig_daq::recover::recover(&args.file, Some(&output))
        .map_err(|e| with_hint(e, &output))
        .with_context(|| format!("recovering {}", args.file.display()))?;
    let how = match &report.input_end {
        End::Finished if report.skipped.is_empty() => "the input was already finished".to_string(),
        End::Finished => "the input was finished, but damaged inside".to_string(),
        End::Unfinished => "the input ended between records".to_string(),
        End::Truncated(why) => format!("the input is cut short or damaged at its end ({why})"),
    };
    println!(
        "{}: {} messages, {} metadata, {} attachments; {how}",
        report.output.display(),
        report.messages,
        report.metadata,
        report.attachments
    );
    for s in &report.skipped {
        println!(
            "skipped {} damaged bytes at byte {}: {} (chunks lost: {}, messages lost: {})",
            s.bytes, s.offset, s.reason, s.chunks, s.messages
        );
    }
    if report.orphaned > 0 {
        println!(
            "dropped {} messages whose channel was in a damaged stretch",
            report.orphaned
        );
    }
    if report.undecodable > 0 {
        println!(
            "dropped {} messages whose contents do not decode (the first: {})",
            report.undecodable,
            report.first_undecodable.as_deref().unwrap_or("?")
        );
    }
    if !report.skipped.is_empty() || report.undecodable > 0 {
        match report.expected_messages {
            Some(n) => println!(
                "lost {} of the {n} messages the input's summary counts",
                report.lost_messages()
            ),
            None => println!("lost at least {} messages", report.lost_messages()),
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The library's error, with what to do when the output cannot be written for lack of rights.
fn with_hint(err: rig_daq::error::Error, output: &Path) -> anyhow::Error {
    let denied = matches!(
        &err,
        rig_daq::error::Error::Io { path, source }
            if path == output && source.kind() == std::io::ErrorKind::PermissionDenied
    );
    if !denied {
        return err.into();
    }
    let dir = output
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    anyhow::Error::new(err).context(format!(
        "cannot write in {dir}: permission denied (choose another -o, or check its owner with \
         ls -ld {dir})",
        dir = dir.display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn parses_file_and_output() {
        let cli = Cli::try_parse_from(["recover", "run.mcap", "-o", "out.mcap"]).unwrap();
        assert_eq!(
            cli.args,
            Args {
                file: "run.mcap".into(),
                output: Some("out.mcap".into())
            }
        );
        assert!(Cli::try_parse_from(["recover"]).is_err());
    }

    #[test]
    fn recovers_a_cut_recording_beside_it_and_refuses_to_overwrite() {
        use rig_daq::recorder::{Recorder, RecorderOptions};
        use rig_daq::sample::{Quantity, Sample, Topic, Unit};
        use std::time::Duration;

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let clock = rig_clock::Clock::virtual_clock();
        let mut rec = Recorder::create(&path, &clock, RecorderOptions::default()).unwrap();
        for tick in 0..400u64 {
            clock.advance(Duration::from_millis(5));
            let s = Sample {
                topic: Topic::new(0, Quantity::Current),
                tick,
                host_time: clock.now(),
                device_time_us: None,
                sequence: None,
                raw: 0,
                value: 0.5,
                unit: Unit::Ampere,
            };
            rec.write(&s).unwrap();
        }
        rec.finish().unwrap();
        // Cut it in the middle of the data, as SIGKILL would.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();

        let args = || Args {
            file: path.clone(),
            output: None,
        };
        assert_eq!(run(args()).unwrap(), ExitCode::SUCCESS);
        let out = dir.path().join("run.recovered.mcap");
        let r = rig_daq::reader::read(&out).unwrap();
        assert_eq!(r.end, End::Finished);
        // 400 samples over 2 s flushed every 250 ms: half the file keeps whole chunks of 50.
        assert!(!r.samples.is_empty() && r.samples.len() < 400);
        assert_eq!(r.samples.len() % 50, 0);
        let err = run(args()).unwrap_err();
        assert!(format!("{err:#}").contains("exists"), "{err:#}");
    }

    #[test]
    fn a_file_with_nothing_to_salvage_fails_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.mcap");
        std::fs::write(&path, b"").unwrap();
        let args = Args {
            file: path.clone(),
            output: None,
        };
        let err = run(args).unwrap_err();
        assert!(format!("{err:#}").contains("empty file"), "{err:#}");
        assert!(!dir.path().join("empty.recovered.mcap").exists());
    }

    #[test]
    fn a_permission_denied_output_gets_a_hint() {
        let out = Path::new("/ro/run.recovered.mcap");
        let err = rig_daq::error::Error::Io {
            path: out.into(),
            source: std::io::ErrorKind::PermissionDenied.into(),
        };
        let text = format!("{:#}", with_hint(err, out));
        assert!(
            text.starts_with("cannot write in /ro: permission denied (choose another -o"),
            "{text}"
        );
        assert!(text.contains("ls -ld /ro"), "{text}");
    }
}
