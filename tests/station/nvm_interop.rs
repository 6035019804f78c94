//! An independent check of the NVM image and the compensation: `tests/interop/nvm_check.py`,
//! written from `docs/nvm.md` and `docs/protocol.md` §10 alone (no strapcal code), decodes an
//! image strapcal wrote and applies it to the raw codes of every frame; its outputs must equal
//! the simulated firmware's COMPENSATED frames to within one binary32 unit in the last place.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

use strapcal::station::Procedure;
use strapcal::storage::RunStatus;
use strapcal_drivers::mock::{BlockSpec, SimBoard, SimDevice};
use strapcal_drivers::nvm::transfer::{read_active_image, write_image};
use strapcal_drivers::nvm::{
    BlockModel, Pendulosity, TemperatureRole, TemperatureTransfer, ThermalGroup, ThermalPolynomial,
    ThermalTarget, decode,
};
use strapcal_drivers::protocol::Request;
use strapcal_drivers::{Board, OutputMode};

use crate::interop::interop_python;
use crate::support::{block, file_store, quick_config};

/// Writes `image` into a fresh simulated `spec`, streams `frames` compensated frames with
/// their raw codes, and returns the CSV the checker reads.
async fn frames_csv(spec: &BlockSpec, image: &[u8], frames: usize) -> String {
    let mut board = SimBoard::new(SimDevice::new(spec.clone()));
    let identity = board.identify().await.unwrap();
    write_image(&mut board, image).await.unwrap();
    let device = board.device_mut();
    for request in [
        Request::SetOutput(OutputMode::Compensated),
        Request::Configure {
            sample_rate_hz: 1000,
            channel_mask: identity.all_channels_mask(),
        },
        Request::StartStream,
    ] {
        assert!(matches!(
            device.handle(request),
            strapcal_drivers::mock::device::Reply::Send(
                strapcal_drivers::protocol::Response::Ack { .. }
            )
        ));
    }
    let n = usize::from(identity.channel_count);
    let mut csv = String::from("sequence");
    for i in 0..n {
        write!(csv, ",code_{i}").unwrap();
    }
    csv.push_str(",status,a_x,a_y,a_z,w_x,w_y,w_z,t_accel,t_gyro\n");
    for _ in 0..frames {
        let (raw, c) = device.next_compensated_traced().expect("streaming");
        write!(csv, "{}", c.sequence).unwrap();
        for code in &raw.codes {
            write!(csv, ",{code}").unwrap();
        }
        write!(csv, ",{}", c.status).unwrap();
        for v in c
            .accel_mps2
            .iter()
            .chain(&c.rate_rad_s)
            .chain(&c.temperature_c)
        {
            write!(csv, ",{v}").unwrap();
        }
        csv.push('\n');
    }
    csv
}

fn checker(dir: &Path, args: &[&str]) -> (i32, serde_json::Value, String) {
    let out = Command::new(interop_python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/nvm_check.py"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json = serde_json::from_str(&stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), json, stderr)
}

/// The image of a calibrated block, and the same model with thermal polynomials and
/// pendulosity added (every step of `docs/nvm.md` §5).
async fn images() -> (BlockSpec, Vec<u8>, Vec<u8>) {
    let spec = block(501);
    let config = quick_config();
    let (_dir, store) = file_store().await;
    let mut opened = crate::acceptance::open(spec.clone(), &config).await;
    let report = crate::acceptance::run(&mut opened, Procedure::Full, &config, &store).await;
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    let image = read_active_image(opened.board.as_mut())
        .await
        .unwrap()
        .expect("the full run wrote the model");
    let mut model: BlockModel = decode(&image).unwrap();
    let t1 = spec.channels.iter().position(|c| c.name == "t1").unwrap() as u8;
    model.accelerometers.as_mut().unwrap().pendulosity = Some(Pendulosity {
        chi_s2_per_m: [2e-6, -3e-6, 1e-6],
        perpendicular_axis: [1, 2, 0],
    });
    model.temperature_sensors = vec![TemperatureTransfer {
        role: TemperatureRole::Accelerometers,
        channel: t1,
        calibrated: true,
        v0_v: 0.25,
        coefficients: vec![25.0, 100.0, -0.5],
        range_v: [-0.15, 0.6],
    }];
    let accel = model.accelerometers.clone().unwrap();
    model.thermal = vec![
        ThermalGroup {
            target: ThermalTarget::Accelerometers,
            index: TemperatureRole::Accelerometers,
            t0_c: 25.0,
            range_c: [-40.0, 60.0],
            margin_c: 1.0,
            polynomials: (0..12u16)
                .map(|t| {
                    let k = usize::from(t);
                    let c0 = if k < 9 {
                        accel.scale_misalignment[k / 3][k % 3]
                    } else {
                        accel.bias_mps2[k - 9]
                    };
                    ThermalPolynomial {
                        target: t,
                        coefficients: vec![c0, 1e-5, -2e-7, 3e-9],
                    }
                })
                .collect(),
        },
        ThermalGroup {
            target: ThermalTarget::Channels,
            index: TemperatureRole::Accelerometers,
            t0_c: 20.0,
            range_c: [-40.0, 60.0],
            margin_c: 1.0,
            polynomials: vec![ThermalPolynomial {
                target: 1,
                coefficients: vec![model.channels[0].gain, 2e-6],
            }],
        },
    ];
    let thermal = model.encode().unwrap();
    (spec, image, thermal)
}

#[tokio::test]
async fn an_independent_python_reader_decodes_strapcal_images_and_compensates_as_the_firmware() {
    let dir = tempfile::tempdir().unwrap();
    let (spec, image, thermal) = images().await;
    let identity = spec.identity();
    let bits = identity.adc_bits.to_string();
    let full_scale = identity.adc_full_scale_v.to_string();
    for (name, bytes) in [("full", &image), ("thermal", &thermal)] {
        let file = dir.path().join(format!("{name}.bin"));
        std::fs::write(&file, bytes).unwrap();
        let (code, json, stderr) = checker(dir.path(), &["decode", file.to_str().unwrap()]);
        assert_eq!(code, 0, "{name}: {stderr}");
        assert_eq!(json["metadata"]["serial"], spec.serial.as_str(), "{json}");
        assert_eq!(json["layout_version"], 1);
        let csv = dir.path().join(format!("{name}.csv"));
        std::fs::write(&csv, frames_csv(&spec, bytes, 2000).await).unwrap();
        let (code, json, stderr) = checker(
            dir.path(),
            &[
                "compensate",
                file.to_str().unwrap(),
                "--adc-bits",
                &bits,
                "--full-scale-v",
                &full_scale,
                "--frames",
                csv.to_str().unwrap(),
            ],
        );
        assert_eq!(code, 0, "{name}: {json}\n{stderr}");
        assert_eq!(json["frames"], 2000, "{json}");
        assert_eq!(json["mismatches"], 0, "{json}");
        println!("{name}: {json}");
    }
    // A damaged image is refused by the independent reader too, with the offset.
    let mut bad = image.clone();
    bad[40] ^= 0x04;
    let file = dir.path().join("bad.bin");
    std::fs::write(&file, &bad).unwrap();
    let (code, _, stderr) = checker(dir.path(), &["decode", file.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.starts_with("invalid image: "), "{stderr}");
}
