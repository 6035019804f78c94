//! The whole channel calibration on the simulated block: in-process, direct and over a pty.

use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, RunContext, calibrate};
use strapcal::storage::RunStatus;
use strapcal_drivers::mock::{SimBoard, SimDevice};

use crate::support::{block, file_store, open, quick_config};

async fn passes_and_recovers_truth(transport: MockTransport, seed: u64) {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    let spec = block(seed);
    let truth = spec.true_channel_coefficients();
    let mut opened = open(spec.clone(), transport, &config).await;
    let report = calibrate(
        opened.board.as_mut(),
        &config,
        &store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .expect("storage works");
    assert_eq!(
        report.status,
        RunStatus::Passed,
        "seed {seed}: {:?}",
        report.reason
    );
    let output = report.output.expect("passed run has output");
    assert_eq!(output.coefficients.len(), 8);
    for c in &output.coefficients {
        let t = truth[c.index as usize];
        // 5 standard uncertainties: a wrong estimate fails, an honest one essentially never does.
        assert!(
            (c.offset_v - t.offset_v).abs() < 5.0 * c.offset_u_v,
            "seed {seed} {}: offset {} vs {} ± {}",
            c.name,
            c.offset_v,
            t.offset_v,
            c.offset_u_v
        );
        assert!(
            (c.gain - t.gain).abs() < 5.0 * c.gain_u,
            "seed {seed} {}: gain {} vs {} ± {}",
            c.name,
            c.gain,
            t.gain,
            c.gain_u
        );
        assert!(
            c.offset_u_v > 0.0 && c.offset_u_v < 2e-6,
            "{}: offset u {}",
            c.name,
            c.offset_u_v
        );
    }
    // Stored, current, and the same numbers.
    let view = store
        .current_coefficients(&spec.serial)
        .await
        .unwrap()
        .expect("current set");
    assert_eq!(Some(view.run_id), report.run_id);
    for (stored, computed) in view.channels.iter().zip(&output.coefficients) {
        assert_eq!(stored.offset_v, computed.offset_v);
        assert_eq!(stored.gain_u, computed.gain_u);
    }
    // Verification recorded with verdicts.
    let verdicts: Vec<_> = report
        .log
        .measurements
        .iter()
        .filter_map(|m| m.verdict.clone())
        .collect();
    assert_eq!(verdicts.len(), 16, "zero and reference check per channel");
    assert!(verdicts.iter().all(|v| v != "fail"));
}

#[tokio::test]
async fn calibrates_over_the_in_process_protocol_path() {
    passes_and_recovers_truth(MockTransport::InProcess, 3).await;
}

#[tokio::test]
async fn calibrates_directly_on_the_simulated_device() {
    passes_and_recovers_truth(MockTransport::Direct, 4).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrates_over_a_real_pty_through_serialport() {
    passes_and_recovers_truth(MockTransport::Pty, 5).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_seed_gives_same_coefficients_on_every_transport() {
    // Serial over a pty, protocol v1 in-process, direct, CANopen on the simulated bus and
    // CANopen through a simulated slcan adapter on a pty: one block, one set of numbers.
    let config = quick_config();
    let transports = [
        MockTransport::Pty,
        MockTransport::Direct,
        MockTransport::InProcess,
        MockTransport::CanSim,
        MockTransport::CanSlcan,
    ];
    let mut results = Vec::new();
    for transport in transports {
        let (_dir, store) = file_store().await;
        let mut opened = open(block(9), transport, &config).await;
        let report = calibrate(
            opened.board.as_mut(),
            &config,
            &store,
            &RunContext::default(),
            &NoProgress,
        )
        .await
        .unwrap();
        let output = report
            .output
            .unwrap_or_else(|| panic!("{transport:?}: {:?}", report.reason));
        results.push((transport, output.coefficients));
    }
    for (transport, coefficients) in &results[1..] {
        assert_eq!(
            coefficients, &results[0].1,
            "{transport:?} differs from {:?}",
            results[0].0
        );
    }
}

#[tokio::test]
async fn a_ten_minute_procedure_runs_on_the_simulated_clock() {
    // N fixed at 500 cycles of 100 samples at 1 kHz: (2·5 stages + 2 verification) × 50 s
    // plus the pilot = 10 minutes of board time, generated as fast as it is consumed.
    let mut station = quick_config().station;
    station.channels.stages = 5;
    station.channels.min_cycles = 500;
    station.channels.max_cycles = 500;
    let config = strapcal::config::Config::from_station(station).unwrap();
    let (_dir, store) = file_store().await;
    let spec = block(31);
    let mut board = SimBoard::new(SimDevice::new(spec.clone()));
    let report = calibrate(
        &mut board,
        &config,
        &store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    assert_eq!(report.output.as_ref().unwrap().plan.cycles, 500);
    let board_time_s = board.device().time_s();
    assert!(board_time_s >= 600.0, "board time {board_time_s} s");
    // 60× more averaging than the quick runs: the offsets' uncertainty shrinks accordingly.
    for c in &report.output.unwrap().coefficients {
        assert!(c.offset_u_v < 0.15e-6, "{}: {}", c.name, c.offset_u_v);
    }
}
