//! Bad hardware: unplugged, silent, saturated, wrong reference, NVM that lies, a jumpy stage.

use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, RunContext, RunReport, calibrate};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::mock::BlockSpec;
use strapcal_drivers::mock::block::Transient;

use crate::support::{block, file_store, open, quick_config};

async fn run(spec: BlockSpec, transport: MockTransport, store: &Store) -> RunReport {
    let config = quick_config();
    let mut opened = open(spec, transport, &config).await;
    calibrate(
        opened.board.as_mut(),
        &config,
        store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .expect("storage works")
}

/// Runs a block that must not pass: checks the status and that nothing became current, and
/// returns the stored reason.
async fn run_not_passing(spec: BlockSpec, transport: MockTransport, status: RunStatus) -> String {
    let (_dir, store) = file_store().await;
    let report = run(spec.clone(), transport, &store).await;
    assert_eq!(report.status, status, "{:?}", report.reason);
    assert!(
        store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .is_none()
    );
    let history = store.history(&spec.serial).await.unwrap();
    assert_eq!(history[0].status, status);
    assert_eq!(
        history[0].reason, report.reason,
        "the reason is stored with the run"
    );
    report.reason.expect("a run that did not pass has a reason")
}

#[tokio::test]
async fn unplugged_mid_run_is_aborted_and_keeps_the_previous_current_set() {
    let (_dir, store) = file_store().await;
    let good = run(block(21), MockTransport::InProcess, &store).await;
    assert_eq!(good.status, RunStatus::Passed);
    let before = store
        .current_coefficients(&block(21).serial)
        .await
        .unwrap()
        .expect("current");

    let mut spec = block(21);
    spec.faults.unplug_after_samples = Some(3_000);
    let report = run(spec.clone(), MockTransport::InProcess, &store).await;
    assert_eq!(report.status, RunStatus::Aborted, "{:?}", report.reason);
    let reason = report.reason.unwrap();
    assert!(
        reason.contains("stage") && reason.contains("disconnected"),
        "{reason}"
    );
    let after = store
        .current_coefficients(&spec.serial)
        .await
        .unwrap()
        .expect("still current");
    assert_eq!(
        after.run_id, before.run_id,
        "the aborted run must not become current"
    );
    let history = store.history(&spec.serial).await.unwrap();
    assert_eq!(history.len(), 2);
    assert_eq!(history[0].status, RunStatus::Aborted);
    assert!(history[0].coefficient_set_id.is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplugged_pty_board_leaves_no_current_coefficients() {
    let mut spec = block(22);
    spec.faults.unplug_after_samples = Some(2_000);
    let reason = run_not_passing(spec, MockTransport::Pty, RunStatus::Aborted).await;
    assert!(
        reason.contains("disconnected") && reason.contains("serial:/dev/pts/"),
        "{reason}"
    );
}

#[tokio::test]
async fn silent_board_times_out_naming_the_step() {
    let mut spec = block(23);
    spec.faults.silent_after_samples = Some(1_500);
    let reason = run_not_passing(spec, MockTransport::InProcess, RunStatus::Aborted).await;
    assert!(
        reason.starts_with("step ") && reason.contains("timeout"),
        "{reason}"
    );
}

#[tokio::test]
async fn saturated_channel_fails_naming_step_and_channel() {
    let mut spec = block(24);
    spec.faults.saturate_channel = Some("gy".into());
    let reason = run_not_passing(spec, MockTransport::Direct, RunStatus::Failed).await;
    assert!(
        reason.contains("step pilot")
            && reason.contains("channel gy")
            && reason.contains("saturated"),
        "{reason}"
    );
}

#[tokio::test]
async fn reference_out_of_tolerance_fails_naming_the_channel() {
    let mut spec = block(25);
    spec.reference.true_v = 9.5; // 5 % low: the certificate says 10 V
    let reason = run_not_passing(spec, MockTransport::Direct, RunStatus::Failed).await;
    assert!(
        reason.contains("stage 1 full_scale")
            && reason.contains("channel ax")
            && reason.contains("reference out of tolerance"),
        "{reason}"
    );
}

#[tokio::test]
async fn nvm_readback_mismatch_fails_the_run() {
    let mut spec = block(26);
    spec.faults.nvm_offset_corruption_v = Some(1e-6);
    let reason = run_not_passing(spec, MockTransport::InProcess, RunStatus::Failed).await;
    assert!(
        reason.contains("nvm_readback") && reason.contains("channel ax"),
        "{reason}"
    );
}

#[tokio::test]
async fn a_disturbed_stage_is_rejected_and_recorded() {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    // Where stage 2's zero acquisition runs: after the pilot and stage 1 (zero + full scale).
    let probe = run(block(27), MockTransport::Direct, &store).await;
    let n = probe.output.expect("passed").plan.cycles;
    let c = &config.station.channels;
    let acquisition = (c.settle_samples + n * c.samples_per_cycle) as u64;
    let pilot = (c.settle_samples + c.pilot_cycles * c.samples_per_cycle) as u64;
    let mut spec = block(27);
    spec.faults.transient = Some(Transient {
        from_sample: pilot + 2 * acquisition,
        samples: acquisition,
        offset_v: 200e-6,
    });
    let (_dir2, store2) = file_store().await;
    let report = run(spec, MockTransport::Direct, &store2).await;
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    let rejected: Vec<_> = report
        .log
        .events
        .iter()
        .filter(|e| e.kind == "stage_rejected")
        .collect();
    assert_eq!(
        rejected.len(),
        8,
        "stage 2 rejected on every channel: {rejected:?}"
    );
    assert!(rejected.iter().all(|e| e.step == "stage 2"), "{rejected:?}");
    let run_id = report.run_id.unwrap();
    let detail = store2
        .run_detail(run_id)
        .await
        .unwrap()
        .expect("stored run");
    assert_eq!(
        detail
            .events
            .iter()
            .filter(|e| e.event.kind == "stage_rejected")
            .count(),
        8
    );
}

/// Runs a seeded block as CANopen node 1 on a simulated bus with `fault` injected.
async fn run_on_faulty_can_bus(
    seed: u64,
    fault: strapcal_drivers::can::SimFault,
) -> (RunReport, Store, tempfile::TempDir) {
    use strapcal_drivers::can::{CanBoard, SimBus};
    use strapcal_drivers::mock::{SimDevice, canopen_node::serve_canopen};
    let config = quick_config();
    let (dir, store) = file_store().await;
    let bus = SimBus::new();
    tokio::spawn(serve_canopen(
        SimDevice::new(block(seed)),
        1,
        bus.node("block"),
    ));
    let mut board = CanBoard::connect(bus.node("station"), 1, config.can_settings())
        .await
        .expect("node answers");
    bus.inject(fault);
    let report = calibrate(
        &mut board,
        &config,
        &store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .expect("storage works");
    (report, store, dir)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn can_bus_faults_abort_the_run_with_nothing_current() {
    use strapcal_drivers::can::SimFault;
    // Bus-off mid-run, an error frame, and a lost TPDO (raw id 0x180 + node 1 = TPDO1).
    //
    // The lost TPDO is planned inside the first stream (the pilot): the node streams ahead of
    // the station, and the sets it sends between the station's last needed sample and the
    // stop (a scheduling-dependent number, up to a full receive queue) count on the bus but
    // are never assembled. A frame number past the first stream therefore names a different
    // set in every run, sometimes one nobody reads; before the pilot no TPDO crosses the bus,
    // so the n-th TPDO1 is always the pilot's set n. Bus errors reach the station wherever
    // they fall (every receive sorts them, a send after bus-off is refused as bus-off), and
    // 10 000 frames fall well within every run (a full run crosses about 20 060 even if the
    // node never ran ahead: 9 streams × 550 sets × 4 TPDOs and some 260 SDO, NMT and
    // heartbeat frames; running ahead only brings frame 10 000 earlier).
    let c = &quick_config().station.channels;
    let pilot_sets = (c.settle_samples + c.pilot_cycles * c.samples_per_cycle) as u64;
    let faults = [
        (
            SimFault::BusOff {
                after_frames: 10_000,
            },
            "bus-off",
        ),
        (
            SimFault::ErrorFrame {
                after_frames: 10_000,
            },
            "error frame",
        ),
        (
            SimFault::Drop {
                id: 0x181,
                nth: pilot_sets / 2,
            },
            "lost",
        ),
    ];
    for (i, (fault, needle)) in faults.into_iter().enumerate() {
        let (report, store, _dir) = run_on_faulty_can_bus(40 + i as u64, fault).await;
        assert_eq!(
            report.status,
            RunStatus::Aborted,
            "{fault:?}: {:?}",
            report.reason
        );
        let reason = report.reason.clone().unwrap();
        assert!(
            reason.starts_with("step ") && reason.to_lowercase().contains(needle),
            "{fault:?}: {reason}"
        );
        if matches!(fault, SimFault::Drop { .. }) {
            assert!(reason.starts_with("step pilot:"), "{fault:?}: {reason}");
        }
        let serial = report.serial.clone().unwrap();
        assert!(
            store.current_coefficients(&serial).await.unwrap().is_none(),
            "{fault:?}"
        );
        let history = store.history(&serial).await.unwrap();
        assert_eq!(
            (
                history.len(),
                history[0].status,
                history[0].coefficient_set_id
            ),
            (1, RunStatus::Aborted, None)
        );
    }
}
