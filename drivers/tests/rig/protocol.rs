//! The positioner protocol's states and the host's use of them (`docs/rig.md` §3):
//! what `STATUS?` and `WAIT` answer in each state, on the simulated positioner and through
//! `SerialRig`; the `ID?` check at connect; `stop` waiting for the table; the resolution of
//! the `POS` angles.

use std::sync::{Arc, Mutex};

use nalgebra::Vector3;
use strapcal_drivers::ErrorKind;
use strapcal_drivers::mock::positioner::serve_lines;
use strapcal_drivers::mock::{PtyPositionerServer, SimPositioner};
use strapcal_drivers::rig::{
    BlockAxis, Orientation, RateCommand, Rig, RigStatus, SerialRig, open_serial_rig,
};
use tokio::io::{AsyncWriteExt, DuplexStream};

use crate::{assert_err, faulty, quick_rig};

/// The 8 body-diagonal gravity directions of the verify positions
/// (`src/station/sensor_run/plan.rs::diagonal_directions`), at heading 0.
pub(crate) fn diagonal_positions() -> Vec<Orientation> {
    let mut out = Vec::new();
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            for sz in [-1.0, 1.0] {
                let g = Vector3::new(sx, sy, sz).normalize();
                out.push(Orientation::from_gravity_dir_block(&g, 0.0).unwrap());
            }
        }
    }
    out
}

/// The angle of the rotation between `a` and `b`, rad (from sine and cosine, so it stays
/// accurate, and a number, near zero).
pub(crate) fn angle_between_rad(a: &Orientation, b: &Orientation) -> f64 {
    let r = (a.c_block_from_ned().transpose() * b.c_block_from_ned()).into_inner();
    let sin = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
    .norm()
        / 2.0;
    let cos = (r.trace() - 1.0) / 2.0;
    sin.atan2(cos)
}

/// A serial rig on an in-process pipe to `positioner`, which the test can still look at.
fn shared(positioner: SimPositioner) -> (SerialRig<DuplexStream>, Arc<Mutex<SimPositioner>>) {
    let (host, device) = tokio::io::duplex(4096);
    let positioner = Arc::new(Mutex::new(positioner));
    tokio::spawn(serve_lines(Arc::clone(&positioner), device));
    (
        SerialRig::new(host, "pipe:positioner", quick_rig()),
        positioner,
    )
}

#[test]
fn status_and_wait_answer_as_documented_in_every_state() {
    let mut p = SimPositioner::new();
    let mut say = |line: &str| p.handle_line(line).join("\n");
    // At rest, settled: SETTLED, and WAIT answers at once.
    assert_eq!(say("STATUS?"), "STATUS SETTLED");
    assert_eq!(say("WAIT 0"), "SETTLED");
    // Moving to a position, then there.
    assert_eq!(say("POS 0 90 0"), "OK");
    assert_eq!(say("STATUS?"), "STATUS MOVING");
    assert_eq!(say("STATUS?"), "STATUS SETTLED");
    assert_eq!(say("WAIT 1000"), "SETTLED");
    // Ramping to a rate, then turning steadily at it: TURNING with the commanded rate.
    assert_eq!(say("RATE X -28.5"), "OK");
    assert_eq!(say("STATUS?"), "STATUS MOVING");
    assert_eq!(say("STATUS?"), "STATUS TURNING X -28.500000");
    assert_eq!(say("WAIT 1000"), "SETTLED", "already turning steadily");
    assert_eq!(say("STATUS?"), "STATUS TURNING X -28.500000");
    // A change of rate ramps again.
    assert_eq!(say("RATE X 10"), "OK");
    assert_eq!(say("STATUS?"), "STATUS MOVING");
    assert_eq!(say("WAIT 1000"), "SETTLED");
    assert_eq!(say("STATUS?"), "STATUS TURNING X 10.000000");
    // A refused command changes nothing.
    assert!(say("RATE X 1000").starts_with("ERR 4 "));
    assert_eq!(say("STATUS?"), "STATUS TURNING X 10.000000");
    // After STOP, decelerating: MOVING; then at rest: SETTLED.
    assert_eq!(say("STOP"), "OK");
    assert_eq!(say("STATUS?"), "STATUS MOVING");
    assert_eq!(say("STATUS?"), "STATUS SETTLED");
    // STOP or RATE 0 at rest is no move; RATE 0 while turning is a stop.
    assert_eq!(say("STOP"), "OK");
    assert_eq!(say("STATUS?"), "STATUS SETTLED");
    assert_eq!(say("RATE Y 0"), "OK");
    assert_eq!(say("STATUS?"), "STATUS SETTLED");
    assert_eq!(say("RATE Y 5"), "OK");
    assert_eq!(say("WAIT 1000"), "SETTLED");
    assert_eq!(say("RATE Y 0"), "OK");
    assert_eq!(say("STATUS?"), "STATUS MOVING");
    assert_eq!(say("STATUS?"), "STATUS SETTLED");

    // Faulted: STATUS ERROR, WAIT fails at once, no new motion; STOP and ID? are answered.
    let mut p = faulty(|f| f.motor_fault = Some(5));
    let mut say = |line: &str| p.handle_line(line).join("\n");
    assert_eq!(say("STATUS?"), "STATUS ERROR 5");
    assert!(say("WAIT 1000").starts_with("ERR 5 "));
    assert!(say("POS 0 0 0").starts_with("ERR 5 "));
    assert!(say("RATE Z 1").starts_with("ERR 5 "));
    assert_eq!(say("STOP"), "OK");
    assert!(say("ID?").starts_with("ID "));
}

#[tokio::test]
async fn serial_rig_reads_every_status() {
    let (mut rig, _positioner) = shared(SimPositioner::new());
    assert_eq!(rig.status().await.unwrap(), RigStatus::Settled);
    let rate = RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap();
    rig.set_rate(&rate).await.unwrap();
    assert_eq!(rig.status().await.unwrap(), RigStatus::Moving);
    match rig.status().await.unwrap() {
        RigStatus::Turning { axis, rate_deg_s } => {
            assert_eq!(axis, BlockAxis::Z);
            assert!((rate_deg_s - 10.0).abs() < 1e-9, "{rate_deg_s}");
        }
        other => panic!("turning steadily, got {other:?}"),
    }
    let (mut rig, _positioner) = shared(faulty(|f| f.motor_fault = Some(5)));
    assert_eq!(rig.status().await.unwrap(), RigStatus::Error(5));
    for bad in [
        "STATUS TURNING W 1",
        "STATUS TURNING Z fast",
        "STATUS TURNING",
    ] {
        let (mut rig, _positioner) = shared(faulty(|f| f.reply_with = Some(bad.into())));
        assert_err(rig.status().await, ErrorKind::Protocol, &["`STATUS?`", bad]);
    }
}

#[tokio::test]
async fn stop_waits_until_the_table_has_stopped() {
    let (mut rig, positioner) = shared(SimPositioner::new());
    let rate = RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap();
    rig.rotate(&rate).await.unwrap();
    rig.stop().await.unwrap();
    let log = positioner.lock().unwrap().log().to_vec();
    let stop = log.iter().position(|l| l == "STOP").expect("STOP sent");
    assert_eq!(log[stop + 1..], ["WAIT 500"], "{log:?}");
    // The next step starts with the table at rest.
    assert_eq!(rig.status().await.unwrap(), RigStatus::Settled);
    // A fault during the stop is the stop's error.
    let (mut rig, _positioner) = shared(faulty(|f| f.motor_fault = Some(5)));
    assert_err(rig.stop().await, ErrorKind::Nack, &["`WAIT 500`", "ERR 5"]);
}

#[tokio::test]
async fn connecting_checks_with_id_that_a_positioner_answers() {
    let server = PtyPositionerServer::start(SimPositioner::new()).unwrap();
    let rig = open_serial_rig(server.path(), &quick_rig()).await.unwrap();
    assert_eq!(rig.identification(), Some("strapcal-sim-positioner 1.0"));
    assert_eq!(server.with_positioner(|p| p.log().to_vec()), ["ID?"]);

    // Something else on the port: the error names the port and what answered.
    let other = faulty(|f| f.reply_with = Some("$GPGGA,123519,4807.038,N".into()));
    let server = PtyPositionerServer::start(other).unwrap();
    let path = server.path().to_owned();
    let err = open_serial_rig(&path, &quick_rig()).await;
    assert_err(
        err,
        ErrorKind::Protocol,
        &[&path, "`ID?`", "\"$GPGGA,123519,4807.038,N\""],
    );

    // Nothing on the port.
    let server = PtyPositionerServer::start(faulty(|f| f.silent = true)).unwrap();
    let path = server.path().to_owned();
    let err = open_serial_rig(&path, &quick_rig()).await;
    assert_err(
        err,
        ErrorKind::Timeout,
        &[
            &path,
            "did not answer `ID?` within 300 ms (nothing received)",
        ],
    );
}

#[tokio::test]
async fn binary_answers_are_shown_escaped_and_truncated() {
    let (host, mut device) = tokio::io::duplex(4096);
    let mut rig = SerialRig::new(host, "pipe:positioner", quick_rig());
    let mut garbage = vec![0xA5u8, 0x5A, 0x01, 0x00];
    garbage.extend(std::iter::repeat_n(0xFFu8, 300));
    device.write_all(&garbage).await.unwrap();
    let err = rig.identify().await;
    assert_err(
        err,
        ErrorKind::Protocol,
        &["pipe:positioner", "\"\\xa5Z\\x01\\x00\\xff", "(256 bytes)"],
    );
    // A line end never comes: the timeout says what was received.
    let (host, mut device) = tokio::io::duplex(4096);
    let mut rig = SerialRig::new(host, "pipe:positioner", quick_rig());
    device.write_all(b"OK?").await.unwrap();
    assert_err(
        rig.identify().await,
        ErrorKind::Timeout,
        &["received \"OK?\" without a line end"],
    );
}

#[tokio::test]
async fn wire_pos_carries_tilted_positions_to_within_a_microradian() {
    let (mut rig, positioner) = shared(SimPositioner::new());
    let mut cases = diagonal_positions();
    cases.push(Orientation::from_euler_zyx_deg(12.345678912, -89.99, 123.456789).unwrap());
    for target in cases {
        rig.move_to(&target).await.unwrap();
        let got = positioner.lock().unwrap().orientation();
        let off_rad = angle_between_rad(&got, &target);
        assert!(off_rad < 1e-6, "{target:?}: off by {off_rad:e} rad");
    }
}
