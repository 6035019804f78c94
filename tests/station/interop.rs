//! Interop with CANopen software nobody here wrote: python-can and python-canopen (PyPI,
//! pinned in `tests/interop/requirements.txt`) as peers of strapcal's CAN side.
//!
//! strapcal's simulated block, served by `strapcal mock-board --can-slcan-pty`, is read by
//! python-canopen's `RemoteNode` SDO client through python-can's slcan interface
//! (`tests/interop/read_block.py`), and every value it reads is checked against what
//! strapcal's side knows. python-canopen checks CiA 301 framing itself (command specifiers,
//! toggle bits, sizes, index echo), so a deviation on either side fails the script.
//!
//! The Python interpreter is `target/interop-venv/bin/python` (created by `.ci/run`), or the
//! one `STRAPCAL_INTEROP_PYTHON` names. When the venv is missing or lacks the packages, the
//! tests create it the same way, under a lock so parallel tests do not race.
//!
//! The forward direction: python-canopen's `LocalNode`, built from the shipped EDS, plays the
//! block behind a small Python slcan adapter emulator (`tests/interop/local_block.py`), and
//! strapcal's SDO client and `CanBoard` read its identity and write and read coefficients.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use strapcal::selector::seed_for_serial;
use strapcal_drivers::can::canopen::objects::{
    PRODUCT_CODE, REVISION, VENDOR_ID, decode_coefficients, serial_number_u32, tpdo_mapping,
    tpdo_mapping_compensated,
};
use strapcal_drivers::can::canopen::pdo::{I24_MAX, I24_MIN, tpdo_cob_id};
use strapcal_drivers::can::canopen::{SdoStep, SdoTransfer};
use strapcal_drivers::can::{CanBoard, CanBus, CanEvent, CanFrame, CanSettings, open_bus};
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::Request;
use strapcal_drivers::{Board, ChannelCoefficients, InputSource, SerialNumber};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's python, creating the venv first if it cannot import the pinned packages.
pub(crate) fn interop_python() -> PathBuf {
    if let Some(python) = std::env::var_os("STRAPCAL_INTEROP_PYTHON") {
        return PathBuf::from(python);
    }
    let venv = root().join("target/interop-venv");
    let python = venv.join("bin/python");
    let ready = || {
        Command::new(&python)
            .args(["-c", "import can, canopen, serial, allantools"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if ready() {
        return python;
    }
    std::fs::create_dir_all(root().join("target")).expect("target directory");
    let lock = std::fs::File::create(root().join("target/interop-venv.lock")).expect("lock file");
    lock.lock().expect("locking the venv lock file");
    if !ready() {
        let run = |cmd: &mut Command| {
            let out = cmd.output().expect("running venv setup");
            assert!(
                out.status.success(),
                "{cmd:?} failed:\n{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        };
        run(Command::new("python3").arg("-m").arg("venv").arg(&venv));
        run(Command::new(venv.join("bin/pip"))
            .args(["install", "-q", "-r"])
            .arg(root().join("tests/interop/requirements.txt")));
    }
    python
}

/// A peer process that prints a pty path on its first stdout line; killed when dropped.
struct Peer {
    child: Child,
    path: String,
}

impl Peer {
    fn start(command: &mut Command) -> Self {
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{command:?} starts: {e}"));
        let mut path = String::new();
        BufReader::new(child.stdout.take().expect("piped stdout"))
            .read_line(&mut path)
            .expect("the peer prints its pty");
        let path = path.trim().to_owned();
        assert!(
            path.starts_with("/dev/pts/"),
            "{command:?} printed {path:?}"
        );
        Self { child, path }
    }

    /// `strapcal mock-board --can-slcan-pty`: strapcal's simulated block.
    fn mock_board(node_id: u8, serial: &str) -> Self {
        Self::start(
            Command::new(env!("CARGO_BIN_EXE_strapcal"))
                .args(["mock-board", "--can-slcan-pty", "--node-id"])
                .arg(node_id.to_string())
                .args(["--serial", serial])
                .stderr(Stdio::null()),
        )
    }

    /// `tests/interop/local_block.py`: python-canopen's LocalNode playing the block.
    fn local_block(node_id: u8, serial: &str, firmware: &str) -> Self {
        Self::start(
            Command::new(interop_python())
                .arg(root().join("tests/interop/local_block.py"))
                .arg("--eds")
                .arg(root().join("docs/strapcal-block.eds"))
                .args(["--node-id", &node_id.to_string()])
                .args(["--serial", serial, "--firmware", firmware]),
        )
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        drop(self.child.stdin.take());
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn read_block(path: &str, node_id: u8, extra: &[&str]) -> Output {
    Command::new(interop_python())
        .arg(root().join("tests/interop/read_block.py"))
        .args(["--channel", path, "--node-id", &node_id.to_string()])
        .arg("--eds")
        .arg(root().join("docs/strapcal-block.eds"))
        .args(extra)
        .output()
        .expect("python runs")
}

fn hex(text: &serde_json::Value) -> Vec<u8> {
    let text = text.as_str().expect("hex string");
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex digit"))
        .collect()
}

/// Host timing with room for a loaded CI machine: these tests are about framing, not time.
fn patient_settings() -> CanSettings {
    CanSettings {
        sdo_timeout: Duration::from_secs(3),
        heartbeat_consumer_time: Duration::from_secs(5),
        ..CanSettings::default()
    }
}

const SETS: usize = 64;
const RATE_HZ: u32 = 2000;

#[test]
fn python_canopen_remote_node_reads_the_simulated_block_as_strapcal_describes_it() {
    let serial = "SB-PY-5";
    let board = Peer::mock_board(5, serial);
    let out = read_block(
        &board.path,
        5,
        &[
            "--rate",
            &RATE_HZ.to_string(),
            "--mask",
            "0xFF",
            "--input",
            "1",
            "--sets",
            &SETS.to_string(),
        ],
    );
    assert!(
        out.status.success(),
        "read_block.py failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");

    // NMT through heartbeats.
    assert_eq!(got["state_before_start"], "PRE-OPERATIONAL");
    assert_eq!(got["state_after_start"], "OPERATIONAL");

    // Identity: the constants of objects.rs and the serial's FNV-1a.
    let identity = &got["identity"];
    assert_eq!(identity["vendor_id"], VENDOR_ID);
    assert_eq!(identity["product_code"], PRODUCT_CODE);
    assert_eq!(identity["revision"], REVISION);
    assert_eq!(identity["serial_number"], serial_number_u32(serial));
    assert_eq!(got["serial_text"], serial);
    assert_eq!(got["device_name"], "strapcal simulated block");

    // Board information as the simulated device reports it over protocol v1.
    let serial_number = SerialNumber::parse(serial).expect("valid serial");
    let spec = BlockSpec::random(seed_for_serial(&serial_number), serial_number);
    let device = SimDevice::new(spec.clone());
    let id = device.identity();
    assert_eq!(got["software_version"], id.firmware_version.as_str());
    let info = &got["board_info"];
    assert_eq!(info["protocol_version"], id.protocol_version);
    assert_eq!(info["channel_count"], id.channel_count);
    assert_eq!(info["adc_bits"], id.adc_bits);
    assert_eq!(info["adc_full_scale_v"].as_f64(), Some(id.adc_full_scale_v));
    assert_eq!(info["max_sample_rate_hz"], id.max_sample_rate_hz);
    assert_eq!(got["channel_names"], serde_json::json!(id.channel_names));

    // Configuration and input selection written by python, read back by python.
    assert_eq!(got["configuration"]["sample_rate_hz"], RATE_HZ);
    assert_eq!(got["configuration"]["channel_mask"], 0xFF);
    assert_eq!(got["input_selection"]["channel_mask"], 0xFF);
    assert_eq!(got["input_selection"]["input"], InputSource::Zero.code());

    // Coefficients: segmented downloads staged, committed, segmented uploads bit-exact.
    assert_eq!(got["nvm_channels_before"], 0);
    assert_eq!(got["nvm_channels_after"], id.channel_count);
    assert_eq!(
        got["coefficients_read_hex"],
        got["coefficients_written_hex"]
    );
    let written: Vec<_> = got["coefficients_written_hex"]
        .as_array()
        .expect("list")
        .iter()
        .map(|h| decode_coefficients(&hex(h)).expect("16-byte entry"))
        .collect();
    assert_eq!(written.len(), usize::from(id.channel_count));

    // TPDO mapping: the EDS and the node over SDO agree with the drivers' mapping.
    for key in ["tpdo_mapping_eds", "tpdo_mapping_sdo"] {
        let maps = got[key].as_array().expect("four TPDO maps");
        assert_eq!(maps.len(), 4, "{key}");
        for (k, map) in maps.iter().enumerate() {
            assert_eq!(map["cob_id"], tpdo_cob_id(k, 5), "{key} TPDO{}", k + 1);
            assert_eq!(map["enabled"], true, "{key}");
            assert_eq!(map["trans_type"], 0xFE, "{key}");
            assert_eq!(entries(map), tpdo_mapping(k), "{key} TPDO{}", k + 1);
        }
    }
    assert_eq!(got["stream_control_after_stop"], 0);

    // TPDOs decoded by python-canopen's PDO maps: counters consecutive from 0, and the
    // codes those of the same simulated device replaying the same requests.
    let sets = got["sample_sets"].as_array().expect("sample sets");
    assert_eq!(sets.len(), SETS);
    let mut replay = SimDevice::new(spec.clone());
    replay.handle(Request::Configure {
        sample_rate_hz: RATE_HZ,
        channel_mask: 0xFF,
    });
    replay.handle(Request::SetInput {
        channel_mask: 0xFF,
        input: InputSource::Zero,
    });
    replay.handle(Request::WriteCoefficients(written.clone()));
    replay.handle(Request::StartStream);
    for (i, set) in sets.iter().enumerate() {
        assert_eq!(set["counter"], i % 256, "sample set {i}");
        let codes: Vec<i64> = replay
            .next_sample()
            .expect("replay streams")
            .codes
            .iter()
            .map(|&c| i64::from(c.clamp(I24_MIN, I24_MAX)))
            .collect();
        assert_eq!(set["codes"], serde_json::json!(codes), "sample set {i}");
    }

    // What python stored, strapcal's own CANopen host reads back from the same block.
    let runtime = tokio::runtime::Runtime::new().expect("tokio runtime");
    let nvm = runtime.block_on(async {
        let bus = open_bus(&format!("slcan:{}@500000", board.path))
            .await
            .expect("slcan bus opens");
        let mut can_board = CanBoard::connect(bus, 5, patient_settings())
            .await
            .expect("CanBoard connects");
        let identity = can_board.identify().await.expect("identify");
        assert_eq!(identity.serial.as_str(), serial);
        let nvm = can_board
            .read_coefficients()
            .await
            .expect("read coefficients");
        // Protocol v2 over CANopen: strapcal writes a model image through 0x2400.
        assert!(identity.has_capability(strapcal_drivers::board::capability::MODEL_IMAGE));
        let image = model_image(&spec, serial);
        strapcal_drivers::nvm::transfer::write_image(&mut can_board, &image)
            .await
            .expect("model written over CANopen");
        (nvm, image)
    });
    let (nvm, image) = nvm;
    assert_eq!(nvm, written);
    // python-canopen reads the active image back, segmented, bit for bit.
    let out = read_block(&board.path, 5, &["--model-only"]);
    assert!(
        out.status.success(),
        "read_block.py --model-only failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(hex(&got["active_image_hex"]), image);
    let status = hex(&got["model_status_hex"]);
    assert_eq!(status.len(), 33, "MODEL_SLOTS body");
    assert_eq!(status[0], 0, "slot A active");

    // Compensated TPDOs (docs/protocol.md §9.7), decoded by python-canopen from the mapping
    // the node reports over SDO in that mode and the EDS's types: at rest, level, the truth
    // model gives gravity and Earth rate.
    let out = read_block(
        &board.path,
        5,
        &[
            "--compensated",
            "--sets",
            "128",
            "--input",
            "0",
            "--mask",
            "0xFF",
        ],
    );
    assert!(
        out.status.success(),
        "read_block.py --compensated failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(
        (got["output_mode"].clone(), got["output_mode_after"].clone()),
        (1.into(), 0.into())
    );
    let maps = got["tpdo_mapping_sdo"].as_array().expect("maps");
    for (k, map) in maps.iter().enumerate() {
        assert_eq!(entries(map), tpdo_mapping_compensated(k), "TPDO{}", k + 1);
    }
    let samples = got["compensated"].as_array().expect("samples");
    assert_eq!(samples.len(), 128);
    let mut sum_f = [0.0f64; 3];
    let mut sum_w = [0.0f64; 3];
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(s["counter"], i % 256, "sample {i}");
        use strapcal_drivers::nvm::CompensationStatus as Bits;
        let status = s["status"].as_u64().expect("U8") as u8;
        assert_eq!(
            status & (Bits::SATURATED | Bits::NO_ACCEL_MODEL | Bits::NO_GYRO_MODEL),
            0,
            "sample {i}: compensation status {status:#04x}"
        );
        assert_eq!(
            s["temperature_centi_c"],
            serde_json::json!([i16::MIN, i16::MIN]),
            "no temperature sensors in this model"
        );
        // The first samples after the switch from zero to sensor input show the sensors'
        // bandwidth settling (about 5 samples at 2000 Hz): the second half is averaged.
        for k in (0..3).filter(|_| i >= 64) {
            sum_f[k] += s["accel_mps2"][k].as_f64().expect("REAL32");
            sum_w[k] += s["rate_rad_s"][k].as_f64().expect("REAL32");
        }
    }
    let f = sum_f.map(|x| x / 64.0);
    let w = sum_w.map(|x| x / 64.0);
    let g = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    assert!((g - 9.81).abs() < 0.02, "|f| = {g} m/s² from {f:?}");
    let rate = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    assert!(rate < 5e-4, "|ω| = {rate} rad/s from {w:?} at rest");
}

/// A TPDO map's entries as python-canopen lists them ([index, sub, bits]), packed as CiA 301
/// mapping entries (index << 16 | sub << 8 | bits).
fn entries(map: &serde_json::Value) -> Vec<u32> {
    map["entries"]
        .as_array()
        .expect("entries")
        .iter()
        .map(|e| {
            let n = |i: usize| e[i].as_u64().expect("number") as u32;
            n(0) << 16 | n(1) << 8 | n(2)
        })
        .collect()
}

/// The model a perfect calibration of `spec` gives, for the CANopen image test.
fn model_image(spec: &BlockSpec, serial: &str) -> Vec<u8> {
    let metadata = strapcal_drivers::nvm::Metadata {
        serial: serial.into(),
        station_id: "interop".into(),
        software_version: "test".into(),
        calibrated_at: "2026-12-17T00:00:00Z".into(),
        run_id: 1,
        sets: Vec::new(),
    };
    spec.truth_model(9.81, metadata)
        .expect("a standard block")
        .encode()
        .expect("encodes")
}

#[test]
fn the_python_reader_fails_clearly_when_no_node_answers() {
    let board = Peer::mock_board(5, "SB-PY-6");
    let out = read_block(&board.path, 9, &["--timeout", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("read_block.py") && stderr.to_lowercase().contains("heartbeat"),
        "{stderr}"
    );
}

/// One SDO upload with strapcal's sans-I/O client over a raw bus (no CanBoard).
async fn sdo_upload(bus: &mut Box<dyn CanBus>, node: u8, index: u16, sub: u8) -> Vec<u8> {
    let (mut transfer, mut request) = SdoTransfer::upload(index, sub);
    loop {
        let frame = CanFrame::standard(0x600 + u16::from(node), &request).expect("SDO frame");
        bus.send(&frame).await.expect("SDO request sent");
        let response = loop {
            match bus.recv(Duration::from_secs(5)).await.expect("bus") {
                Some(CanEvent::Frame(f)) if f.id().raw() == 0x580 + u32::from(node) => break f,
                Some(_) => {}
                None => panic!("no SDO answer for 0x{index:04X}:{sub}"),
            }
        };
        match transfer.on_response(response.data()) {
            Ok(SdoStep::Send(next)) => request = next,
            Ok(SdoStep::Done(value)) => return value,
            Err(e) => panic!("SDO upload 0x{index:04X}:{sub} failed: {e:?}"),
        }
    }
}

#[test]
fn strapcal_reaches_a_python_canopen_local_node_built_from_the_eds() {
    let serial = "SB-LOCAL-7";
    let peer = Peer::local_block(7, serial, "py-canopen-2.4.1");
    let runtime = tokio::runtime::Runtime::new().expect("tokio runtime");
    runtime.block_on(async {
        let mut bus = open_bus(&format!("slcan:{}@500000", peer.path))
            .await
            .expect("slcan bus opens through the python adapter");
        // Identity 0x1018 through strapcal's SDO client, from python's SDO server.
        let u32_of = |v: Vec<u8>| u32::from_le_bytes(v.try_into().expect("4 bytes"));
        assert_eq!(u32_of(sdo_upload(&mut bus, 7, 0x1018, 1).await), VENDOR_ID);
        assert_eq!(
            u32_of(sdo_upload(&mut bus, 7, 0x1018, 2).await),
            PRODUCT_CODE
        );
        assert_eq!(u32_of(sdo_upload(&mut bus, 7, 0x1018, 3).await), REVISION);
        assert_eq!(
            u32_of(sdo_upload(&mut bus, 7, 0x1018, 4).await),
            serial_number_u32(serial)
        );
        // The same node as a board: NMT start, heartbeat consumer, IDENTIFY over SDO.
        let mut board = CanBoard::connect(bus, 7, patient_settings())
            .await
            .expect("CanBoard connects");
        let identity = board.identify().await.expect("identify");
        assert_eq!(identity.serial.as_str(), serial);
        assert_eq!(identity.firmware_version, "py-canopen-2.4.1");
        // The EDS says version 2 (it lists the model image 0x2400).
        assert_eq!(identity.protocol_version, 2);
        assert_eq!(identity.adc_bits, 24);
        assert_eq!(identity.adc_full_scale_v, 10.24);
        assert_eq!(identity.max_sample_rate_hz, 4000);
        assert_eq!(
            identity.channel_names,
            ["ax", "ay", "az", "gx", "gy", "gz", "t1", "t2"]
        );
        board.configure(1000, 0xFF).await.expect("configure");
        // Segmented downloads, the commit, segmented uploads: bit-exact REAL64 pairs.
        let coefficients: Vec<ChannelCoefficients> = (0..8)
            .map(|i| ChannelCoefficients {
                offset_v: -2.5e-4 * f64::from(i + 1) + 1.0 / 7.0 * 1e-6,
                gain: 1.0 - 3.0e-5 * f64::from(i) + std::f64::consts::E * 1e-9,
            })
            .collect();
        assert!(
            board
                .read_coefficients()
                .await
                .expect("empty table")
                .is_empty()
        );
        board
            .write_coefficients(&coefficients)
            .await
            .expect("write coefficients");
        assert_eq!(
            board.read_coefficients().await.expect("read coefficients"),
            coefficients
        );
    });
}
