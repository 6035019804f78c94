//! Procedure `acceptance` on simulated v2 blocks: a block calibrated by `full` (which writes
//! its model into the block) is accepted; a block whose model was altered, or is stale after
//! a new channel calibration, is not, with the reason named; and the residuals' uncertainties
//! are honest over many seeded blocks (mean z² and 95 % coverage).

use strapcal::config::{Config, StationConfig};
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::station::boards::{OpenedBoard, open_mock_with_rig};
use strapcal::station::{NoProgress, Procedure, RunContext, RunReport, calibrate_with_rig};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::mock::{BlockSpec, Pacing};
use strapcal_drivers::nvm::decode;
use strapcal_drivers::nvm::transfer::{read_active_image, write_image};
use strapcal_drivers::rig::Rig;

use crate::support::{block, file_store, quick_config};

fn config() -> Config {
    let mut station: StationConfig = quick_config().station;
    station.sensors.dwell_s = 1.0;
    Config::from_station(station).expect("valid configuration")
}

/// `spec` on the direct transport, moved by the simulated rig.
pub(crate) async fn open(spec: BlockSpec, config: &Config) -> OpenedBoard {
    open_mock_with_rig(
        spec,
        MockTransport::Direct,
        config,
        Pacing::Simulated,
        &RigChoice::Sim,
    )
    .await
    .unwrap()
}

/// Runs `procedure` on `opened`.
pub(crate) async fn run(
    opened: &mut OpenedBoard,
    procedure: Procedure,
    config: &Config,
    store: &Store,
) -> RunReport {
    calibrate_with_rig(
        opened.board.as_mut(),
        opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
        config,
        store,
        &RunContext {
            procedure,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .unwrap()
}

/// z = value / u of every acceptance residual of run `run_id`.
async fn z_scores(store: &Store, run_id: i64) -> Vec<f64> {
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    detail
        .measurements
        .iter()
        .filter(|m| m.step.starts_with("acceptance: "))
        .map(|m| m.value / m.u)
        .collect()
}

#[tokio::test]
async fn a_calibrated_block_is_accepted_an_altered_or_stale_model_is_not() {
    let config = config();
    let (_dir, store) = file_store().await;
    let mut opened = open(block(301), &config).await;
    let full = run(&mut opened, Procedure::Full, &config, &store).await;
    assert_eq!(full.status, RunStatus::Passed, "{:?}", full.reason);
    let written = full.model_write.expect("a v2 block gets its model");
    assert!(written.active, "{}", written.message);

    let accepted = run(&mut opened, Procedure::Acceptance, &config, &store).await;
    assert_eq!(accepted.status, RunStatus::Passed, "{:?}", accepted.reason);
    let run_id = accepted.run_id.unwrap();
    // 6 positions and 2 rates × 6 axis senses, 6 residuals each.
    assert_eq!(z_scores(&store, run_id).await.len(), (6 + 12) * 6);
    let serial = full.serial.clone().unwrap();
    let view = store.current_coefficients(&serial).await.unwrap().unwrap();
    let acceptance = view.acceptance.expect("served");
    assert!(acceptance.accepted && acceptance.reasons.is_empty());
    assert_eq!(acceptance.run_id, run_id);
    // Served over HTTP: the API, the device page, and the certificate of the full run.
    let mut server = crate::http::Server::start(store.clone()).await;
    let (status, json) = server
        .get_json(&format!("/api/devices/{serial}/coefficients"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(json["acceptance"]["accepted"], true, "{json}");
    assert_eq!(json["model"]["outcome"], "active", "{json}");
    let (status, page) = server.get(&format!("/devices/{serial}")).await;
    assert_eq!(status, 200);
    assert!(
        page.contains("Accepted: the compensated block met"),
        "{page}"
    );
    assert!(
        page.contains("Model in the block: active, slot A"),
        "{page}"
    );
    let (status, cert) = server
        .get_json(&format!("/api/runs/{}/certificate", full.run_id.unwrap()))
        .await;
    assert_eq!(status, 200);
    let line = cert["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["label"] == "acceptance of the compensated block")
        .unwrap_or_else(|| panic!("{cert}"));
    assert!(
        line["text"]
            .as_str()
            .unwrap()
            .starts_with(&format!("accepted by run {run_id}")),
        "{line}"
    );
    server.stop().await;

    // The same model with 5 °/h more gyro bias on X, its metadata unchanged: a block whose
    // NVM was altered (or written from a bad file).
    let image = read_active_image(opened.board.as_mut())
        .await
        .unwrap()
        .unwrap();
    let mut model = decode(&image).unwrap();
    model.gyros.as_mut().unwrap().bias_rad_s[0] += 5f64.to_radians() / 3600.0;
    write_image(opened.board.as_mut(), &model.encode().unwrap())
        .await
        .unwrap();
    let altered = run(&mut opened, Procedure::Acceptance, &config, &store).await;
    assert_eq!(altered.status, RunStatus::Failed);
    let reason = altered.reason.unwrap();
    assert!(
        reason.contains("corrupted model: the block's gyros section differs"),
        "{reason}"
    );
    assert!(reason.contains("gyro_x at position"), "{reason}");
    assert!(reason.contains("outside"), "{reason}");
    let view = store.current_coefficients(&serial).await.unwrap().unwrap();
    let acceptance = view.acceptance.unwrap();
    assert!(!acceptance.accepted);
    assert!(
        acceptance
            .reasons
            .iter()
            .any(|r| r.starts_with("corrupted model"))
    );

    // Put the right model back, then recalibrate the channels only: the model in the block
    // (and the sensor sets) are now stale.
    write_image(opened.board.as_mut(), &image).await.unwrap();
    let channels = run(&mut opened, Procedure::Channels, &config, &store).await;
    assert_eq!(channels.status, RunStatus::Passed);
    let stale = run(&mut opened, Procedure::Acceptance, &config, &store).await;
    assert_eq!(stale.status, RunStatus::Failed);
    let reason = stale.reason.unwrap();
    assert!(reason.contains("the stored sets make no model"), "{reason}");
    assert!(reason.contains("stale combination"), "{reason}");
}

/// Over many seeded blocks (`STRAPCAL_SEEDS`, default 12): the acceptance residuals of
/// calibrated blocks against their u. The figures of the closing note come from 100.
/// `acceptance.after_calibration`: a passing `full` that wrote its model is followed by an
/// acceptance run of its own; a `channels` run (no model written) is not.
#[tokio::test]
async fn acceptance_follows_a_calibration_when_configured() {
    let mut station: StationConfig = config().station;
    station.acceptance.after_calibration = true;
    let config = Config::from_station(station).expect("valid configuration");
    let (_dir, store) = file_store().await;
    let mut opened = open(block(303), &config).await;
    let full = run(&mut opened, Procedure::Full, &config, &store).await;
    assert_eq!(full.status, RunStatus::Passed, "{:?}", full.reason);
    let accepted = full.acceptance.expect("an acceptance run followed");
    assert_eq!(accepted.status, RunStatus::Passed, "{:?}", accepted.reason);
    let run_id = accepted.run_id.unwrap();
    assert!(run_id > full.run_id.unwrap());
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.procedure, "acceptance");
    assert_eq!(z_scores(&store, run_id).await.len(), (6 + 12) * 6);
    let channels = run(&mut opened, Procedure::Channels, &config, &store).await;
    assert_eq!(channels.status, RunStatus::Passed, "{:?}", channels.reason);
    assert!(channels.acceptance.is_none());
}

/// Over CANopen the same path holds: the model goes in through 0x2400 (`docs/protocol.md`
/// §9.6) and acceptance reads the compensated TPDOs (§9.7).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_block_on_canopen_is_written_and_accepted() {
    let config = config();
    let (_dir, store) = file_store().await;
    let mut opened = open_mock_with_rig(
        block(302),
        MockTransport::CanSim,
        &config,
        Pacing::Simulated,
        &RigChoice::Sim,
    )
    .await
    .unwrap();
    let full = run(&mut opened, Procedure::Full, &config, &store).await;
    assert_eq!(full.status, RunStatus::Passed, "{:?}", full.reason);
    let written = full.model_write.expect("a v2 node gets its model");
    assert!(written.active, "{}", written.message);
    let accepted = run(&mut opened, Procedure::Acceptance, &config, &store).await;
    assert_eq!(accepted.status, RunStatus::Passed, "{:?}", accepted.reason);
    let z = z_scores(&store, accepted.run_id.unwrap()).await;
    assert_eq!(z.len(), (6 + 12) * 6);
    assert!(opened.board.link_stats().lost_samples == 0);
}

#[tokio::test]
async fn acceptance_residuals_are_honest_over_many_blocks() {
    let seeds: u64 = std::env::var("STRAPCAL_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(12);
    let first: u64 = std::env::var("STRAPCAL_FIRST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(400);
    let config = config();
    let (_dir, store) = file_store().await;
    let (mut z2, mut n, mut within, mut accepted) = (0.0, 0usize, 0usize, 0u64);
    let (mut z2_accel, mut n_accel, mut z2_gyro, mut n_gyro) = (0.0, 0usize, 0.0, 0usize);
    for seed in first..first + seeds {
        let mut opened = open(block(seed), &config).await;
        let full = run(&mut opened, Procedure::Full, &config, &store).await;
        assert_eq!(
            full.status,
            RunStatus::Passed,
            "seed {seed}: {:?}",
            full.reason
        );
        let report = run(&mut opened, Procedure::Acceptance, &config, &store).await;
        accepted += u64::from(report.status == RunStatus::Passed);
        let detail = store
            .run_detail(report.run_id.unwrap())
            .await
            .unwrap()
            .unwrap();
        for m in detail
            .measurements
            .iter()
            .filter(|m| m.step.starts_with("acceptance: "))
        {
            let z = m.value / m.u;
            z2 += z * z;
            n += 1;
            within += usize::from(z.abs() <= 1.96);
            if m.name.starts_with("accel") {
                z2_accel += z * z;
                n_accel += 1;
            } else {
                z2_gyro += z * z;
                n_gyro += 1;
            }
        }
    }
    let mean_z2 = z2 / n as f64;
    let coverage = within as f64 / n as f64;
    println!(
        "acceptance over {seeds} blocks: {n} residuals, mean z² {mean_z2:.3} (accel {:.3}, \
         gyro {:.3}), |z| ≤ 1.96 in {:.2} %, accepted {accepted}",
        z2_accel / n_accel as f64,
        z2_gyro / n_gyro as f64,
        100.0 * coverage
    );
    // The residuals of one block share its parameter errors (they are correlated), so the
    // bands are wider than for independent z: mean z² within 0.7–1.35, coverage 92–98 %.
    assert!((0.7..1.35).contains(&mean_z2), "mean z² {mean_z2}");
    assert!((0.92..0.98).contains(&coverage), "coverage {coverage}");
    assert!(accepted >= seeds * 9 / 10, "accepted {accepted} of {seeds}");
}
