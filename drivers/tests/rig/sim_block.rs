//! The simulated rig (and the simulated positioner) moving the simulated block: its
//! accelerometer and gyro channels read what the motion model says, Earth rate included.

use strapcal_drivers::Board;
use strapcal_drivers::mock::block::{EARTH_RATE_RAD_S, SensorSpec};
use strapcal_drivers::mock::{
    self, BlockSpec, MotionHandle, MotionSite, MotionState, Pacing, PtyBoardServer,
    PtyPositionerServer, SimBoard, SimDevice, SimPositioner,
};
use strapcal_drivers::rig::{BlockAxis, Orientation, RateCommand, Rig, SimRig, open_serial_rig};
use strapcal_drivers::transport::{SerialSettings, open_serial};

use crate::{quick_link, quick_rig, spec};

/// Per-channel mean of the sensor inputs in volts, skipping the settling samples.
async fn mean_volts(board: &mut dyn Board) -> Vec<f64> {
    let identity = board.identify().await.unwrap();
    let channels = identity.channel_names.len();
    board
        .configure(1000, identity.all_channels_mask())
        .await
        .unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    while samples.len() < 4200 {
        let room = 4200 - samples.len();
        board.read_samples(&mut samples, room).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    let kept = &samples[200..4200];
    (0..channels)
        .map(|i| {
            kept.iter().map(|s| f64::from(s.codes[i])).sum::<f64>() * identity.volts_per_code()
                / kept.len() as f64
        })
        .collect()
}

/// What channel `i` of `spec` reads (after its ADC path) for a sensor output of `v_sensor`.
fn through_adc(spec: &BlockSpec, i: usize, v_sensor: f64) -> f64 {
    let ch = &spec.channels[i];
    (1.0 + ch.adc_gain_error) * v_sensor + ch.adc_offset_v
}

/// Accelerometer `i` for a specific force of `f_g` g along its axis.
fn accel_v(spec: &BlockSpec, i: usize, f_g: f64) -> f64 {
    let SensorSpec::Accelerometer {
        bias_g,
        scale_error_ppm,
        v_per_g,
        ..
    } = spec.channels[i].sensor
    else {
        panic!("channel {i} is an accelerometer")
    };
    through_adc(
        spec,
        i,
        v_per_g * ((1.0 + scale_error_ppm * 1e-6) * f_g + bias_g),
    )
}

/// Gyro `i` for a rate of `w_deg_s` about its axis and `f_g` g along it.
fn gyro_v(spec: &BlockSpec, i: usize, w_deg_s: f64, f_g: f64) -> f64 {
    let SensorSpec::Gyro {
        bias_deg_h,
        g_sensitivity_deg_h_per_g,
        scale_error_ppm,
        v_per_deg_s,
        ..
    } = spec.channels[i].sensor
    else {
        panic!("channel {i} is a gyro")
    };
    let drift_deg_s = (bias_deg_h + g_sensitivity_deg_h_per_g * f_g) / 3600.0;
    through_adc(
        spec,
        i,
        v_per_deg_s * (w_deg_s * (1.0 + scale_error_ppm * 1e-6) + drift_deg_s),
    )
}

/// 5 µV: well above the noise of a 4000-sample mean (≤ 0.5 µV) and quantization.
const TOL_V: f64 = 5e-6;

fn assert_close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() < TOL_V,
        "{what}: read {got:.7} V, expected {want:.7} V"
    );
}

#[tokio::test]
async fn simulated_rig_turns_the_block_and_the_channels_follow() {
    let spec = spec(11);
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut device);
    let mut board = SimBoard::new(device);
    let u_deg_s = EARTH_RATE_RAD_S.to_degrees();
    let (sin, cos) = 55f64.to_radians().sin_cos();

    // At rest (no command yet): Z up, X north; Earth rate U·cos φ on X, U·sin φ on Z.
    let v = mean_volts(&mut board).await;
    assert_close("az at rest", v[2], accel_v(&spec, 2, 1.0));
    assert_close("gx at rest", v[3], gyro_v(&spec, 3, u_deg_s * cos, 0.0));
    assert_close("gz at rest", v[5], gyro_v(&spec, 5, u_deg_s * sin, 1.0));

    // +X up: ax reads +1 g, az only its bias.
    rig.position(&Orientation::face_up(BlockAxis::X, true))
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("ax, +X up", v[0], accel_v(&spec, 0, 1.0));
    assert_close("ay, +X up", v[1], accel_v(&spec, 1, 0.0));
    assert_close("az, +X up", v[2], accel_v(&spec, 2, 0.0));
    // X is vertical now: it senses the vertical Earth rate and the g-sensitive drift.
    assert_close("gx, +X up", v[3], gyro_v(&spec, 3, u_deg_s * sin, 1.0));

    // −Y up.
    rig.position(&Orientation::face_up(BlockAxis::Y, false))
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("ay, −Y up", v[1], accel_v(&spec, 1, -1.0));

    // Back to Z up, then 10 °/s about Z: gz gains 10 °/s on top of the vertical Earth rate;
    // the horizontal Earth rate averages out over whole revolutions, so gx reads its drift.
    rig.position(&Orientation::z_up_x_north()).await.unwrap();
    let still = mean_volts(&mut board).await;
    rig.rotate(&RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap())
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    assert_close(
        "gz at +10 °/s",
        v[5],
        gyro_v(&spec, 5, 10.0 + u_deg_s * sin, 1.0),
    );
    assert_close("gx while turning", v[3], gyro_v(&spec, 3, 0.0, 0.0));
    assert_close("az while turning", v[2], accel_v(&spec, 2, 1.0));
    let step_v = gyro_v(&spec, 5, 10.0, 0.0) - gyro_v(&spec, 5, 0.0, 0.0);
    assert_close("gz step", v[5] - still[5], step_v);
    // The Earth-rate term is far above the tolerance: a model without it would fail here.
    assert!(gyro_v(&spec, 5, u_deg_s * sin, 0.0) - gyro_v(&spec, 5, 0.0, 0.0) > 100.0 * TOL_V);
    rig.stop().await.unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("gz stopped", v[5], still[5]);
}

#[tokio::test]
async fn an_attached_rig_at_rest_changes_nothing() {
    let spec = spec(12);
    let mut moved = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut moved);
    rig.position(&Orientation::z_up_x_north()).await.unwrap();
    let mut with_rig = SimBoard::new(moved);
    let mut without = SimBoard::new(SimDevice::new(spec));
    for board in [&mut with_rig as &mut dyn Board, &mut without] {
        board.configure(1000, 0xFF).await.unwrap();
        board.start_stream().await.unwrap();
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    with_rig.read_samples(&mut a, 500).await.unwrap();
    without.read_samples(&mut b, 500).await.unwrap();
    assert_eq!(a, b);
}

#[tokio::test]
async fn simulated_rig_moves_the_block_behind_the_protocol_path() {
    let spec = spec(13);
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut device);
    let mut board = mock::in_process(device, quick_link());
    rig.position(&Orientation::face_up(BlockAxis::X, false))
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("ax, −X up", v[0], accel_v(&spec, 0, -1.0));
    assert!(rig.describe().starts_with("sim"));
}

#[tokio::test]
async fn block_and_positioner_each_on_a_pty() {
    let spec = spec(14);
    let mut device = SimDevice::new(spec.clone());
    let site = MotionSite::from_environment(&spec.environment);
    let handle = MotionHandle::new(MotionState::at_rest(&spec.environment));
    device.attach_motion(&handle);
    let board_server = PtyBoardServer::start(device, Pacing::Simulated).unwrap();
    let rig_server = PtyPositionerServer::start(SimPositioner::new().drive(handle, site)).unwrap();
    let mut board = open_serial(
        board_server.path(),
        &SerialSettings::default(),
        quick_link(),
    )
    .unwrap();
    let mut rig = open_serial_rig(rig_server.path(), &quick_rig()).unwrap();

    rig.position(&Orientation::face_up(BlockAxis::Y, true))
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("ay, +Y up", v[1], accel_v(&spec, 1, 1.0));
    assert_close("az, +Y up", v[2], accel_v(&spec, 2, 0.0));
    let (sin, _) = 55f64.to_radians().sin_cos();
    rig.rotate(&RateCommand::new(BlockAxis::Y, -20f64.to_radians()).unwrap())
        .await
        .unwrap();
    let v = mean_volts(&mut board).await;
    let u_deg_s = EARTH_RATE_RAD_S.to_degrees();
    assert_close(
        "gy at −20 °/s",
        v[4],
        gyro_v(&spec, 4, -20.0 + u_deg_s * sin, 1.0),
    );
}
