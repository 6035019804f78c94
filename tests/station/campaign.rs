//! Smoke test of the fault campaign (`examples/fault_campaign.rs`) with tiny counts, so the
//! campaign cannot rot: each part runs through the same code as the full campaign.

#[path = "../../examples/fault_campaign/mod.rs"]
mod fault_campaign;

use fault_campaign::{PartReport, corruption, disconnects, kills};

/// The failed checks of `report`, except those named in `known`.
fn failures<'a>(report: &'a PartReport, known: &[&str]) -> Vec<&'a fault_campaign::Check> {
    report
        .checks
        .iter()
        .filter(|c| !c.ok && !known.contains(&c.name.as_str()))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn campaign_disconnects_abort_every_run_and_keep_the_database_sound() {
    let dir = tempfile::tempdir().unwrap();
    // The in-process transports only: the pty ones can time out instead of seeing the pulled
    // plug on a loaded machine (docs/reliability.md, "Noticed, not fixed"); the campaign
    // runs them all.
    use disconnects::{TRANSPORTS, Transport};
    let options = disconnects::DisconnectOptions {
        runs: 5,
        seed: 17,
        transports: TRANSPORTS
            .into_iter()
            .filter(|t| !matches!(t, Transport::Pty | Transport::CanSlcan))
            .collect(),
    };
    let report = disconnects::run(&options, &dir.path().join("d.db"))
        .await
        .unwrap();
    println!("{report}");
    assert!(report.passed(), "{report}");
    assert_eq!(
        report.checks.len(),
        6,
        "probes, runs and the four audit checks"
    );
    assert!(
        report
            .figures
            .iter()
            .any(|(name, value)| name == "faulted runs by status" && value.contains("aborted")),
        "{report}"
    );
}

/// Every check holds, including that each killed run is `interrupted` after the next start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn campaign_kills_leave_a_sound_database_and_no_set_from_a_killed_run() {
    let dir = tempfile::tempdir().unwrap();
    // Seed 5 draws noise / in-process and full / direct.
    let options = kills::KillOptions {
        kills: 2,
        seed: 5,
        strapcal: env!("CARGO_BIN_EXE_strapcal").into(),
    };
    let report = kills::run(&options, dir.path()).await.unwrap();
    println!("{report}");
    let interrupted = "every killed run interrupted after the next start";
    assert!(
        report.checks.iter().any(|c| c.name == interrupted),
        "{report}"
    );
    assert_eq!(failures(&report, &[]).len(), 0, "{report}");
}

#[test]
fn campaign_corruption_accepts_no_corrupted_sample_in_ten_thousand_frames() {
    let options = corruption::CorruptionOptions {
        frames: 10_000,
        byte_error_rate: 0.01,
        bare_decoder: false,
        seed: 3,
    };
    let counts = corruption::measure(&options);
    assert_eq!(counts.frames, 10_000);
    // About 39 % of 49-byte frames meet a replaced byte at 1 %; every one is rejected.
    assert!(
        (3_000..5_000).contains(&counts.damaged_frames),
        "{counts:?}"
    );
    assert!(
        counts.crc_errors + counts.framing_errors > 3_000,
        "{counts:?}"
    );
    let report = corruption::run(&options).unwrap();
    assert!(report.passed(), "{report}");
}
