//! A station is many blocks: several boards from one configuration, one task per board.

use std::sync::Arc;

use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, Progress, RunContext, calibrate_all};
use strapcal::storage::RunStatus;

use crate::support::{block, file_store, open, quick_config};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn six_blocks_calibrate_concurrently_each_with_its_own_run() {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    // Every way of reaching a block at once: serial over a pty, in-process protocol v1,
    // direct, CANopen on a simulated bus, CANopen behind an slcan adapter on a pty.
    let transports = [
        MockTransport::Pty,
        MockTransport::InProcess,
        MockTransport::Direct,
        MockTransport::CanSim,
        MockTransport::CanSlcan,
        MockTransport::Pty,
    ];
    let mut boards = Vec::new();
    for (i, transport) in transports.into_iter().enumerate() {
        boards.push(open(block(100 + i as u64), transport, &config).await);
    }
    let reports = calibrate_all(
        boards,
        &config,
        &store,
        &RunContext::default(),
        |_| -> Arc<dyn Progress> { Arc::new(NoProgress) },
    )
    .await
    .expect("storage works");
    assert_eq!(reports.len(), 6);
    let mut run_ids = Vec::new();
    for (i, (report, truth)) in reports.iter().enumerate() {
        let spec = truth.as_ref().expect("mock truth");
        assert_eq!(
            report.serial.as_ref(),
            Some(&spec.serial),
            "reports come back in board order"
        );
        assert_eq!(
            report.status,
            RunStatus::Passed,
            "board {i}: {:?}",
            report.reason
        );
        let current = store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .expect("current set");
        assert_eq!(Some(current.run_id), report.run_id);
        // Each block got its own coefficients, not a neighbour's.
        let truth = spec.true_channel_coefficients();
        for c in &current.channels {
            assert!((c.offset_v - truth[c.index as usize].offset_v).abs() < 5.0 * c.offset_u_v);
        }
        run_ids.push(report.run_id.unwrap());
    }
    run_ids.sort();
    run_ids.dedup();
    assert_eq!(run_ids.len(), 6);
    assert_eq!(store.devices().await.unwrap().len(), 6);
}
