//! The block's NVM as a transaction (issue #9): a write that does not verify is undone, the
//! run records what the block holds (`new`, `restored`, `unverified`), and the device views
//! say plainly when the block's NVM does not hold the current set. Over the real pty path,
//! and the direct transport for the fault combinations (schema and HTTP: `nvm_views`).

use strapcal::config::Config;
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::station::boards::open_mock_with_rig;
use strapcal::station::{NoProgress, Procedure, RunContext, RunReport, calibrate};
use strapcal::storage::{NvmState, RunStatus, Store};
use strapcal_drivers::mock::{BlockSpec, Pacing, SimBoard, SimDevice};
use strapcal_drivers::rig::Rig;
use strapcal_drivers::{Board, ChannelCoefficients};

use crate::support::{block, file_store, open, quick_config};

/// Calibrates (procedure `channels`) whatever `board` is.
pub(crate) async fn channels(board: &mut dyn Board, config: &Config, store: &Store) -> RunReport {
    calibrate(board, config, store, &RunContext::default(), &NoProgress)
        .await
        .expect("storage works")
}

/// The current channel set of `spec`'s serial as the NVM table it should be.
async fn current_table(store: &Store, spec: &BlockSpec) -> Vec<(usize, f64, f64)> {
    let view = store
        .current_coefficients(&spec.serial)
        .await
        .unwrap()
        .expect("a current set");
    view.channels
        .iter()
        .map(|c| (c.index as usize, c.offset_v, c.gain))
        .collect()
}

/// Whether `nvm` holds `table` bit for bit.
fn holds(nvm: &[ChannelCoefficients], table: &[(usize, f64, f64)]) -> bool {
    table.iter().all(|&(i, offset_v, gain)| {
        nvm.get(i).is_some_and(|c| {
            c.offset_v.to_bits() == offset_v.to_bits() && c.gain.to_bits() == gain.to_bits()
        })
    })
}

/// The NVM event kinds a run recorded, in order.
async fn nvm_events(store: &Store, run_id: i64) -> Vec<String> {
    let detail = store.run_detail(run_id).await.unwrap().expect("stored run");
    detail
        .events
        .iter()
        .filter(|e| e.event.step == "nvm")
        .map(|e| e.event.kind.clone())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readback_mismatch_over_the_pty_restores_the_previous_set() {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    // One board on a pty for two runs: the second run's write (write 2) is corrupted.
    let mut spec = block(61);
    spec.faults.nvm_offset_corruption_v = Some(1e-6);
    spec.faults.nvm_corrupt_writes = vec![2];
    let mut opened = open(spec.clone(), MockTransport::Pty, &config).await;

    let first = channels(opened.board.as_mut(), &config, &store).await;
    assert_eq!(first.status, RunStatus::Passed, "{:?}", first.reason);
    assert_eq!(first.log.nvm_state, Some(NvmState::New));
    let passed_set = current_table(&store, &spec).await;

    let second = channels(opened.board.as_mut(), &config, &store).await;
    assert_eq!(second.status, RunStatus::Failed, "{:?}", second.reason);
    let reason = second.reason.clone().unwrap();
    assert!(
        reason.contains("nvm_readback")
            && reason.contains("channel ax")
            && reason.contains("restored"),
        "{reason}"
    );
    assert_eq!(second.log.nvm_state, Some(NvmState::Restored));

    // The block holds the first run's set again, read over the pty.
    let nvm = opened.board.read_coefficients().await.unwrap();
    assert!(
        holds(&nvm, &passed_set),
        "NVM {nvm:?} vs current {passed_set:?}"
    );

    let history = store.history(&spec.serial).await.unwrap();
    assert_eq!(history[0].nvm_state, Some(NvmState::Restored));
    assert_eq!(history[1].nvm_state, Some(NvmState::New));
    assert_eq!(
        nvm_events(&store, second.run_id.unwrap()).await,
        ["nvm_read", "nvm_not_verified", "nvm_restored"]
    );
    assert_eq!(
        nvm_events(&store, first.run_id.unwrap()).await,
        ["nvm_read", "nvm_verified"]
    );
    let view = store
        .current_coefficients(&spec.serial)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        view.run_id,
        first.run_id.unwrap(),
        "the failed run is not current"
    );
    let nvm_view = view.nvm.expect("a run touched the NVM");
    assert_eq!(
        (nvm_view.state, nvm_view.run_id, nvm_view.holds_current_set),
        (NvmState::Restored, second.run_id.unwrap(), true),
        "{}",
        nvm_view.message
    );
}

/// One fault combination on the direct transport, after a clean first run (write 1).
struct Case {
    name: &'static str,
    corrupt_writes: Vec<u64>,
    fail_writes: Vec<u64>,
    silent_after_write: Option<u64>,
    status: RunStatus,
    state: NvmState,
    events: &'static [&'static str],
}

#[tokio::test]
async fn nvm_fault_combinations_on_the_direct_transport() {
    use NvmState::{New, Restored, Unverified};
    let case = |name, corrupt: &[u64], fail: &[u64], silent, status, state, events| Case {
        name,
        corrupt_writes: corrupt.to_vec(),
        fail_writes: fail.to_vec(),
        silent_after_write: silent,
        status,
        state,
        events,
    };
    let restored: &[&str] = &["nvm_read", "nvm_not_verified", "nvm_restored"];
    let unverified: &[&str] = &["nvm_read", "nvm_not_verified", "nvm_unverified"];
    let cases = [
        case(
            "clean",
            &[],
            &[],
            None,
            RunStatus::Passed,
            New,
            &["nvm_read", "nvm_verified"],
        ),
        case(
            "write corrupted",
            &[2],
            &[],
            None,
            RunStatus::Failed,
            Restored,
            restored,
        ),
        case(
            "write and restore corrupted",
            &[2, 3],
            &[],
            None,
            RunStatus::Failed,
            Unverified,
            unverified,
        ),
        case(
            "write fails (NACK)",
            &[],
            &[2],
            None,
            RunStatus::Aborted,
            Restored,
            restored,
        ),
        case(
            "write and restore fail",
            &[],
            &[2, 3],
            None,
            RunStatus::Aborted,
            Unverified,
            unverified,
        ),
        case(
            "silent after the write",
            &[],
            &[],
            Some(2),
            RunStatus::Aborted,
            Unverified,
            unverified,
        ),
        case(
            "corrupted, silent at the restore",
            &[2],
            &[],
            Some(3),
            RunStatus::Failed,
            Unverified,
            unverified,
        ),
        case(
            "write fails, restore corrupted",
            &[3],
            &[2],
            None,
            RunStatus::Aborted,
            Unverified,
            unverified,
        ),
    ];
    let config = quick_config();
    for (i, c) in cases.into_iter().enumerate() {
        let mut spec = block(70 + i as u64);
        // Corruption only where listed (an empty list would corrupt every write).
        if !c.corrupt_writes.is_empty() {
            spec.faults.nvm_offset_corruption_v = Some(2e-6);
            spec.faults.nvm_corrupt_writes = c.corrupt_writes.clone();
        }
        spec.faults.nvm_fail_writes = c.fail_writes.clone();
        spec.faults.nvm_silent_after_write = c.silent_after_write;
        let (_dir, store) = file_store().await;
        let mut board = SimBoard::new(SimDevice::new(spec.clone()));
        let first = channels(&mut board, &config, &store).await;
        assert_eq!(
            first.status,
            RunStatus::Passed,
            "{}: {:?}",
            c.name,
            first.reason
        );
        let passed_set = current_table(&store, &spec).await;

        let report = channels(&mut board, &config, &store).await;
        assert_eq!(report.status, c.status, "{}: {:?}", c.name, report.reason);
        assert_eq!(report.log.nvm_state, Some(c.state), "{}", c.name);
        let run_id = report.run_id.unwrap();
        assert_eq!(nvm_events(&store, run_id).await, c.events, "{}", c.name);
        let history = store.history(&spec.serial).await.unwrap();
        assert_eq!(history[0].nvm_state, Some(c.state), "{}", c.name);

        let nvm = board.device().nvm();
        let current = current_table(&store, &spec).await;
        let view = store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .unwrap()
            .nvm
            .expect("NVM touched");
        assert_eq!((view.state, view.run_id), (c.state, run_id), "{}", c.name);
        match c.state {
            New => {
                assert!(holds(nvm, &current), "{}", c.name);
                assert_ne!(current, passed_set, "{}: the new set is current", c.name);
            }
            Restored => {
                assert!(holds(nvm, &passed_set), "{}: {nvm:?}", c.name);
                assert_eq!(current, passed_set, "{}", c.name);
                let reason = report.reason.clone().unwrap();
                assert!(
                    reason.contains("restored and read back"),
                    "{}: {reason}",
                    c.name
                );
            }
            Unverified => {
                let reason = report.reason.clone().unwrap();
                assert!(
                    reason.contains("matches no stored set"),
                    "{}: {reason}",
                    c.name
                );
                assert!(!view.message.is_empty() && view.message.contains("no stored set"));
            }
        }
        // Holding the current set: new and restored here (the previous run wrote it).
        assert_eq!(
            view.holds_current_set,
            c.state != Unverified,
            "{}: {}",
            c.name,
            view.message
        );
        let devices = store.devices().await.unwrap();
        assert_eq!(devices[0].nvm.as_ref(), Some(&view), "{}", c.name);
    }
}

#[tokio::test]
async fn a_restore_to_a_blank_nvm_does_not_hold_any_current_set() {
    // First run on a fresh block, its only write corrupted: the blank NVM comes back as the
    // neutral table, which is no stored set, and the device has no current set at all.
    let config = quick_config();
    let (_dir, store) = file_store().await;
    let mut spec = block(80);
    spec.faults.nvm_offset_corruption_v = Some(1e-6);
    spec.faults.nvm_corrupt_writes = vec![1];
    let mut board = SimBoard::new(SimDevice::new(spec.clone()));
    let report = channels(&mut board, &config, &store).await;
    assert_eq!(report.status, RunStatus::Failed, "{:?}", report.reason);
    assert_eq!(report.log.nvm_state, Some(NvmState::Restored));
    let neutral = ChannelCoefficients {
        offset_v: 0.0,
        gain: 1.0,
    };
    assert!(board.device().nvm().iter().all(|c| *c == neutral));
    assert!(
        store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .is_none()
    );
    let device = store.devices().await.unwrap().remove(0);
    let nvm = device.nvm.expect("NVM touched");
    assert_eq!(nvm.state, NvmState::Restored);
    assert!(!nvm.holds_current_set, "{}", nvm.message);
    assert!(nvm.message.contains("does not hold"), "{}", nvm.message);
}

#[tokio::test]
async fn a_restore_to_contents_that_are_not_the_current_set_says_so() {
    // Run 1 passes on one simulated block (its set is current); a fresh block of the same
    // serial (blank NVM) then fails its write: the restore brings back the blank contents,
    // which are not run 1's set, though the current set is still run 1's.
    let config = quick_config();
    let (_dir, store) = file_store().await;
    let spec = block(81);
    let first = channels(
        &mut SimBoard::new(SimDevice::new(spec.clone())),
        &config,
        &store,
    )
    .await;
    assert_eq!(first.status, RunStatus::Passed, "{:?}", first.reason);
    let mut faulty = spec.clone();
    faulty.faults.nvm_offset_corruption_v = Some(1e-6);
    faulty.faults.nvm_corrupt_writes = vec![1];
    let second = channels(&mut SimBoard::new(SimDevice::new(faulty)), &config, &store).await;
    assert_eq!(second.log.nvm_state, Some(NvmState::Restored));
    let view = store
        .current_coefficients(&spec.serial)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(view.run_id, first.run_id.unwrap());
    let nvm = view.nvm.unwrap();
    assert_eq!(
        (nvm.state, nvm.holds_current_set),
        (NvmState::Restored, false)
    );
    assert!(
        nvm.message
            .contains("does not hold the current channel set"),
        "{}",
        nvm.message
    );
}

#[tokio::test]
async fn runs_that_never_write_the_nvm_have_no_nvm_state() {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    let mut spec = block(82);
    spec.faults.saturate_channel = Some("az".into());
    let report = channels(
        &mut SimBoard::new(SimDevice::new(spec.clone())),
        &config,
        &store,
    )
    .await;
    assert_eq!(report.status, RunStatus::Failed);
    assert_eq!(report.log.nvm_state, None);
    let noise = calibrate(
        &mut SimBoard::new(SimDevice::new(block(82))),
        &config,
        &store,
        &RunContext {
            procedure: Procedure::Noise,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(noise.status, RunStatus::Passed, "{:?}", noise.reason);
    let history = store.history(&spec.serial).await.unwrap();
    assert_eq!(history.len(), 2);
    assert!(history.iter().all(|r| r.nvm_state.is_none()), "{history:?}");
    assert_eq!(store.devices().await.unwrap()[0].nvm, None);
    for run in &history {
        assert!(nvm_events(&store, run.id).await.is_empty());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_full_procedure_restores_a_write_that_does_not_verify() {
    let mut station = quick_config().station;
    station.sensors.dwell_s = 1.0;
    let config = Config::from_station(station).unwrap();
    let (_dir, store) = file_store().await;
    let mut spec = block(83);
    spec.faults.nvm_offset_corruption_v = Some(1e-6);
    spec.faults.nvm_corrupt_writes = vec![1];
    let mut opened = open_mock_with_rig(
        spec.clone(),
        MockTransport::Direct,
        &config,
        Pacing::Simulated,
        &RigChoice::Sim,
    )
    .await
    .unwrap();
    let report = strapcal::station::calibrate_with_rig(
        opened.board.as_mut(),
        opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
        &config,
        &store,
        &RunContext {
            procedure: Procedure::Full,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(report.status, RunStatus::Failed, "{:?}", report.reason);
    assert!(report.reason.unwrap().contains("nvm_readback"));
    assert_eq!(report.log.nvm_state, Some(NvmState::Restored));
    assert!(
        store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .is_none()
    );
    let history = store.history(&spec.serial).await.unwrap();
    assert_eq!(
        (history[0].procedure.as_str(), history[0].nvm_state),
        ("full", Some(NvmState::Restored))
    );
}
