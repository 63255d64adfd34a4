//! The suite against the in-process mock module on a virtual clock: deterministic and fast.
//! The same over real PTYs: against `rig mock module` in its own process in `tests/check_module.rs`
//! (the CLI), against the reference firmware under simavr in
//! `drivers/tests/firmware_conformance.rs`.

use super::*;
use crate::mock::module::serve::ModuleLink;
use crate::mock::module::{Break, MockModule, ModuleConfig};
use rig_clock::Clock;

fn against(config: ModuleConfig) -> Report {
    let clock = Clock::virtual_clock();
    let id = config.id;
    let module = MockModule::new(config, clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    run_on(&mut link, &Options::new(id), clock)
}

#[test]
fn the_mock_module_passes_every_check() {
    let r = against(ModuleConfig::default());
    assert!(r.passed(), "{}", r.table());
    let (p, f, s) = r.counts();
    assert_eq!((p, f, s), (CHECKS.len() - 1, 0, 1), "{}", r.table());
    // The one skip: the wrap is 5½ minutes away at seq 0.
    let wrap = r.results.iter().find(|x| x.name == "seq-wrap").unwrap();
    assert!(
        matches!(&wrap.verdict, Verdict::Skip { reason } if reason.starts_with("not checked: needs 32")),
        "{wrap:?}"
    );
}

#[test]
fn the_wrap_is_checked_when_it_is_near() {
    let r = against(ModuleConfig {
        first_seq: 65_400,
        id: 9,
        ..ModuleConfig::default()
    });
    assert_eq!(r.counts(), (CHECKS.len(), 0, 0), "{}", r.table());
}

#[test]
fn a_late_time_sync_reply_fails_only_the_time_sync_check() {
    // Late but within rig's 100 ms: allowed (docs/protocol.md, Timing), everything passes.
    let r = against(ModuleConfig {
        sync_reply_delay_us: 30_000,
        ..ModuleConfig::default()
    });
    assert!(r.passed(), "{}", r.table());
    // Past it: the time-sync check fails, and no other check fails for it.
    let r = against(ModuleConfig {
        sync_reply_delay_us: 150_000,
        ..ModuleConfig::default()
    });
    assert_eq!(r.failed_names(), ["time-sync"], "{}", r.table());
}

/// Each of the mock module's breaks and the checks it must fail, exactly.
const BREAKS: &[(Break, &[&str])] = &[
    (Break::Watchdog, &["unknown-mode-running", "watchdog"]),
    (
        Break::BadFrame,
        &[
            "crc-bad",
            "bad-frame-kinds",
            "resync-after-garbage",
            "over-long-run",
        ],
    ),
    (Break::Crc, &["crc-bad"]),
    (
        Break::UnknownMode,
        &["unknown-mode-idle", "unknown-mode-running"],
    ),
    (Break::StopBroadcast, &["stop-all-broadcast"]),
    (Break::Seq, &["seq-contiguous"]),
    (Break::OtherId, &["other-id-ignored"]),
    (
        Break::Heartbeat,
        &[
            "heartbeat-running",
            "heartbeat-feeds",
            "heartbeat-reserved-state",
        ],
    ),
];

#[test]
fn each_break_fails_its_own_checks_by_name() {
    assert_eq!(BREAKS.len(), Break::ALL.len());
    for (b, want) in BREAKS {
        let r = against(ModuleConfig {
            breaks: vec![*b],
            ..ModuleConfig::default()
        });
        assert_eq!(&r.failed_names(), want, "{b:?}:\n{}", r.table());
    }
}

#[test]
fn the_table_shows_a_failure_with_what_was_expected() {
    let r = Report {
        module: 1,
        results: vec![
            CheckResult {
                name: "crc-bad",
                section: "Serial carrier; FAULT",
                verdict: Verdict::Fail {
                    expected: "1 FAULT BAD_FRAME".into(),
                    got: "IDENTITY (id 1)".into(),
                },
                elapsed_ms: 3,
            },
            CheckResult {
                name: "seq-wrap",
                section: "SAMPLE",
                verdict: Verdict::Skip {
                    reason: "not checked".into(),
                },
                elapsed_ms: 1,
            },
        ],
    };
    assert_eq!(
        r.table(),
        "      check     section                detail\n\
         FAIL  crc-bad   Serial carrier; FAULT\n\
         \x20     expected: 1 FAULT BAD_FRAME\n\
         \x20     got:      IDENTITY (id 1)\n\
         SKIP  seq-wrap  SAMPLE                 not checked\n\
         module 0x01: 0 passed, 1 failed, 1 skipped\n"
    );
    assert!(!r.passed());
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["results"][0]["verdict"], "fail");
    assert_eq!(json["results"][0]["got"], "IDENTITY (id 1)");
}
