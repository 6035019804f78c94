//! The temperature chamber (`docs/chamber.md`): the serial chamber against the simulated
//! chamber on a real pseudo-terminal (through `serialport`), the manual chamber answered
//! through in-memory streams, and a chamber next to a rig acting on one simulated block.

use std::time::Duration;

use strapcal_drivers::chamber::{
    Chamber, ChamberFaults, ChamberState, HeaterLimit, PromptChamber, PromptChamberSettings,
    SerialChamber, SerialChamberSettings, SimChamber, open_serial_chamber,
};
use strapcal_drivers::mock::chamber_server::SIM_CHAMBER_ID;
use strapcal_drivers::mock::{
    AirHandle, AirSettings, BlockSpec, PtyChamberServer, PtyPositionerServer, SimBoard, SimDevice,
    SimPositioner,
};
use strapcal_drivers::rig::{BlockAxis, Orientation, Rig, SimRig};
use strapcal_drivers::{Board, ErrorKind, SerialNumber};
use tokio::io::{AsyncReadExt, BufReader, DuplexStream};

fn quick() -> SerialChamberSettings {
    SerialChamberSettings {
        baud: 9600,
        answer_timeout: Duration::from_millis(300),
    }
}

/// Air without overshoot, so Holding is reached once and stays.
fn air() -> AirHandle {
    AirHandle::new(AirSettings {
        damping: 1.0,
        tau_s: 10.0,
        ..AirSettings::default()
    })
}

fn assert_err<T: std::fmt::Debug>(
    result: strapcal_drivers::Result<T>,
    kind: ErrorKind,
    words: &[&str],
) {
    let err = result.unwrap_err();
    assert_eq!(err.kind(), kind, "{err}");
    for word in words {
        assert!(err.to_string().contains(word), "{err:?} lacks {word:?}");
    }
}

async fn served(chamber: SimChamber) -> (PtyChamberServer, SerialChamber<DuplexStream>) {
    let server = PtyChamberServer::start(chamber).unwrap();
    let host = open_serial_chamber(server.path(), &quick()).await.unwrap();
    (server, host)
}

#[tokio::test]
async fn connects_with_id_limits_and_probe() {
    let (server, host) = served(SimChamber::new(air()).with_probe(0.25, 3)).await;
    assert_eq!(host.identification(), Some(SIM_CHAMBER_ID));
    assert_eq!(
        host.describe(),
        format!("serial chamber on {}", server.path())
    );
    let l = host.limits();
    assert_eq!(
        (l.min_c, l.max_c, l.max_ramp_c_per_min),
        (-70.0, 180.0, 5.0)
    );
    assert_eq!(server.lines_received(), ["ID?", "LIMITS?", "PROBE?"]);
}

#[tokio::test]
async fn sets_a_ramp_and_reads_the_status_through_the_pty() {
    let air = air();
    let (server, mut host) = served(SimChamber::new(air.clone()).with_probe(0.25, 3)).await;
    let probe_error = server.with_chamber(|c| c.probe_error_c());
    let s = host.status().await.unwrap();
    assert_eq!(s.state, ChamberState::Idle);
    assert!((s.air_c - 25.0 - probe_error).abs() < 1e-3, "{s:?}");
    assert_eq!(s.probe_u_c, 0.25);
    assert!(probe_error.abs() <= 0.25);

    host.set_setpoint(40.0, Some(2.5)).await.unwrap();
    assert_eq!(server.lines_received().last().unwrap(), "SET 40.000 2.500");
    air.advance_to(60.0);
    let s = host.status().await.unwrap();
    assert_eq!(s.state, ChamberState::Ramping);
    assert_eq!((s.setpoint_c, s.ramp_c_per_min), (40.0, Some(2.5)));
    assert!(
        s.air_c > 25.5 && s.air_c < 28.0,
        "2.5 °C/min for a minute: {s:?}"
    );
    assert!(s.alarm.is_none());

    air.advance_to(3600.0);
    let s = host.status().await.unwrap();
    assert_eq!(s.state, ChamberState::Holding);
    assert!((s.air_c - 40.0 - probe_error).abs() < 1e-3, "{s:?}");

    // As fast as it can: no ramp on the wire, MAX back.
    host.set_setpoint(-20.0, None).await.unwrap();
    assert_eq!(server.lines_received().last().unwrap(), "SET -20.000");
    let s = host.status().await.unwrap();
    assert_eq!((s.setpoint_c, s.ramp_c_per_min), (-20.0, None));

    host.stop().await.unwrap();
    assert_eq!(host.status().await.unwrap().state, ChamberState::Idle);
}

#[tokio::test]
async fn an_out_of_range_setpoint_is_refused_before_sending() {
    let (server, mut host) = served(SimChamber::new(air())).await;
    let port = server.path().to_owned();
    assert_err(
        host.set_setpoint(200.0, None).await,
        ErrorKind::OutOfRange,
        &[&port, "200", "-70", "180", "not sent"],
    );
    assert_err(
        host.set_setpoint(-80.0, Some(1.0)).await,
        ErrorKind::OutOfRange,
        &[&port, "-80"],
    );
    assert_err(
        host.set_setpoint(40.0, Some(6.0)).await,
        ErrorKind::OutOfRange,
        &[&port, "ramp 6", "5"],
    );
    assert_err(
        host.set_setpoint(f64::NAN, None).await,
        ErrorKind::InvalidInput,
        &[&port],
    );
    assert!(
        server
            .lines_received()
            .iter()
            .all(|l| !l.starts_with("SET")),
        "{:?}",
        server.lines_received()
    );
    // The limits themselves are accepted.
    host.set_setpoint(180.0, Some(5.0)).await.unwrap();
}

#[tokio::test]
async fn the_chambers_alarm_is_an_error_naming_the_chamber() {
    let air = air();
    let (server, mut host) = served(SimChamber::new(air.clone()).with_faults(ChamberFaults {
        alarm_at: Some((100.0, "overtemperature 92.1 C".to_owned())),
        ..ChamberFaults::default()
    }))
    .await;
    let port = server.path().to_owned();
    host.set_setpoint(85.0, None).await.unwrap();
    air.advance_to(50.0);
    assert_eq!(host.status().await.unwrap().state, ChamberState::Ramping);
    air.advance_to(100.0);
    assert_err(
        host.status().await,
        ErrorKind::ChamberAlarm,
        &["serial chamber on", &port, "overtemperature 92.1 C"],
    );
    // The raw report shows it for a display.
    let report = host.report().await.unwrap();
    assert_eq!(report.alarm.as_deref(), Some("overtemperature 92.1 C"));
    // A new setpoint is refused while alarmed (ERR 5), STOP is what a station does.
    assert_err(
        host.set_setpoint(20.0, None).await,
        ErrorKind::ChamberAlarm,
        &[&port, "overtemperature"],
    );
    host.stop().await.unwrap();
    assert_err(host.status().await, ErrorKind::ChamberAlarm, &[&port]);
}

#[tokio::test]
async fn a_link_dropped_mid_run_is_a_disconnect_naming_the_port() {
    let air = air();
    let (server, mut host) = served(SimChamber::new(air.clone())).await;
    let port = server.path().to_owned();
    host.set_setpoint(60.0, Some(2.0)).await.unwrap();
    air.advance_to(30.0);
    host.status().await.unwrap();
    server.drop_link();
    assert_err(host.status().await, ErrorKind::Disconnected, &[&port]);
    // It stays gone.
    assert_err(host.stop().await, ErrorKind::Disconnected, &[&port]);
}

#[tokio::test]
async fn a_chamber_gone_at_a_simulated_time_drops_the_link() {
    let air = air();
    let (server, mut host) = served(SimChamber::new(air.clone()).with_faults(ChamberFaults {
        disconnect_at_s: Some(120.0),
        ..ChamberFaults::default()
    }))
    .await;
    let port = server.path().to_owned();
    host.set_setpoint(60.0, None).await.unwrap();
    air.advance_to(119.0);
    host.status().await.unwrap();
    air.advance_to(121.0);
    assert_err(
        host.status().await,
        ErrorKind::Disconnected,
        &[&port, "closed the link after `STATUS?`"],
    );
}

#[tokio::test]
async fn garbage_and_silence_are_clear_errors_naming_the_port_and_the_line() {
    let (server, mut host) = served(SimChamber::new(air())).await;
    let port = server.path().to_owned();

    // Not printable ASCII.
    server.reply_next_with(b"\x01\x02\xffSTATUS\r\n".to_vec());
    assert_err(
        host.status().await,
        ErrorKind::Protocol,
        &[
            &port,
            "`STATUS?`",
            "not printable ASCII",
            r#""\x01\x02\xffSTATUS\r\n""#,
        ],
    );
    // Resynchronised (`ID?` first, docs/chamber.md §3): the next command gets its own
    // answer.
    assert_eq!(host.status().await.unwrap().state, ChamberState::Idle);
    // Printable, but not a STATUS line.
    server.reply_next_with(b"STATUS hot 40 MAX HOLDING\r\n".to_vec());
    assert_err(
        host.status().await,
        ErrorKind::Protocol,
        &[
            &port,
            "`STATUS?`",
            "\"STATUS hot 40 MAX HOLDING\"",
            "expected `STATUS <air_c>",
        ],
    );
    assert_eq!(host.status().await.unwrap().state, ChamberState::Idle);
    // An unknown state word.
    server.reply_next_with(b"STATUS 25 25 MAX WARM\r\n".to_vec());
    assert_err(host.status().await, ErrorKind::Protocol, &["WARM"]);
    assert_eq!(host.status().await.unwrap().state, ChamberState::Idle);

    // A silent chamber: Timeout naming the port and the command.
    server.set_silent(true);
    assert_err(
        host.set_setpoint(30.0, None).await,
        ErrorKind::Timeout,
        &[
            &port,
            "did not answer `SET 30.000`",
            "nothing received",
            "9600 baud",
        ],
    );
    server.set_silent(false);
    host.set_setpoint(30.0, None).await.unwrap();

    // A line cut short: Timeout, showing what came.
    server.reply_next_with(b"STATUS 25.0".to_vec());
    assert_err(
        host.status().await,
        ErrorKind::Timeout,
        &[
            &port,
            "`STATUS?`",
            r#"received "STATUS 25.0" without a line end"#,
        ],
    );
    assert_eq!(host.status().await.unwrap().setpoint_c, 30.0);
}

#[tokio::test]
async fn a_wrong_or_silent_port_fails_at_connect_naming_it_and_what_answered() {
    // A positioner answers ID? but not LIMITS?.
    let positioner = PtyPositionerServer::start(SimPositioner::new()).unwrap();
    let port = positioner.path().to_owned();
    assert_err(
        open_serial_chamber(&port, &quick()).await,
        ErrorKind::Nack,
        &[
            &format!("opening chamber port {port}: no chamber answers there"),
            "ERR 1 unknown command",
            "LIMITS?",
        ],
    );

    // A chamber saying nothing.
    let server = PtyChamberServer::start(SimChamber::new(air())).unwrap();
    server.set_silent(true);
    let port = server.path().to_owned();
    assert_err(
        open_serial_chamber(&port, &quick()).await,
        ErrorKind::Timeout,
        &[&port, "no chamber answers there", "did not answer `ID?`"],
    );

    // Something answering gibberish (a fresh pty: the failed host's bridge may still hold
    // the last one's exclusive lock for a moment).
    let server = PtyChamberServer::start(SimChamber::new(air())).unwrap();
    let port = server.path().to_owned();
    server.reply_next_with(b"hello\r\n".to_vec());
    assert_err(
        open_serial_chamber(&port, &quick()).await,
        ErrorKind::Protocol,
        &[&port, "answered `ID?` with \"hello\""],
    );

    // No such port.
    assert_err(
        open_serial_chamber("/dev/strapcal-no-such-port", &quick()).await,
        ErrorKind::Io,
        &["/dev/strapcal-no-such-port"],
    );
}

// ---------------------------------------------------------------------------------------
// The manual chamber

#[tokio::test]
async fn the_manual_chamber_asks_the_operator_and_reasks_a_bad_reading() {
    let answers = "\n8x5\n850\n\n84.7\nhm\n\na\n";
    let (prompts, mut transcript) = tokio::io::duplex(1 << 16);
    let settings = PromptChamberSettings {
        probe_u_c: 0.3,
        ..PromptChamberSettings::default()
    };
    let mut chamber = PromptChamber::new(
        BufReader::new(answers.as_bytes()),
        prompts,
        "prompt:test",
        settings,
    );
    assert_eq!(chamber.describe(), "manual chamber (prompt:test)");

    // Out of range: refused before the operator is asked.
    assert_err(
        chamber.set_setpoint(500.0, None).await,
        ErrorKind::OutOfRange,
        &["manual chamber (prompt:test)", "500"],
    );
    chamber.set_setpoint(85.0, Some(2.0)).await.unwrap();
    let s = chamber.status().await.unwrap();
    assert_eq!(s.air_c, 84.7);
    assert_eq!(s.probe_u_c, 0.3);
    assert_eq!(s.state, ChamberState::Holding);
    assert_eq!((s.setpoint_c, s.ramp_c_per_min), (85.0, Some(2.0)));
    // "hm" repeats the question, Enter confirms.
    chamber.stop().await.unwrap();
    assert_err(
        chamber.status().await,
        ErrorKind::Aborted,
        &[
            "manual chamber (prompt:test)",
            "operator aborted at: the reference probe reading",
        ],
    );
    assert_err(
        chamber.status().await,
        ErrorKind::Disconnected,
        &["operator input closed"],
    );
    drop(chamber);
    let mut text = String::new();
    transcript.read_to_string(&mut text).await.unwrap();
    let expected = [
        "Set the chamber to 85.00 °C, ramp 2.00 °C/min.\n\
         Press Enter when the chamber is set to 85.00 °C at 2.00 °C/min (a + Enter aborts): ",
        "Type the chamber's reference probe reading in °C (e.g. 24.8), then Enter \
         (a + Enter aborts): ",
        "\"8x5\" is not a number. Type the reading in °C (e.g. 24.8): ",
        "850 °C is not a plausible chamber reading (-90 … 200 °C). Type the reading in °C \
         (e.g. 24.8): ",
        "Nothing was typed. Type the reading in °C (e.g. 24.8): ",
        "Stop the chamber (heating and cooling off).\n\
         Press Enter when the chamber is stopped (a + Enter aborts): ",
        "Press Enter to confirm, or a + Enter to abort: ",
    ];
    let mut rest = text.as_str();
    for part in expected {
        let at = rest
            .find(part)
            .unwrap_or_else(|| panic!("{part:?} not in order in {text:?}"));
        rest = &rest[at + part.len()..];
    }
    assert!(!text.contains("500"), "{text}");
}

// ---------------------------------------------------------------------------------------
// A chamber and a rig acting on one block

/// What a station holds: a rig and a chamber, separate parts, chosen at run time.
struct Parts {
    rig: Box<dyn Rig>,
    chamber: Box<dyn Chamber>,
}

async fn mean_code(board: &mut SimBoard, channel: usize, n: usize) -> f64 {
    let mut samples = Vec::new();
    while samples.len() < n {
        let mut more = Vec::new();
        board
            .read_samples(&mut more, n - samples.len())
            .await
            .unwrap();
        samples.extend(more);
    }
    samples[n / 2..]
        .iter()
        .map(|s| f64::from(s.codes[channel]))
        .sum::<f64>()
        / (n - n / 2) as f64
}

/// A two-axis table in a chamber: the rig turns the block, the chamber heats the air
/// around it, both on one simulated block. `SimDevice::attach_air` is being added on
/// another branch; until then the test advances the air to the device's clock itself,
/// as an attached device will.
#[tokio::test]
async fn a_rig_and_a_chamber_act_on_one_simulated_block() {
    let spec = BlockSpec::random(31, SerialNumber::parse("CHAMBER-31").unwrap());
    let mut device = SimDevice::new(spec);
    let rig = SimRig::for_device(&mut device);
    let air = air();
    let mut parts = Parts {
        rig: Box::new(rig),
        chamber: Box::new(SimChamber::new(air.clone())),
    };
    let mut board = SimBoard::new(device);
    board.configure(100, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();

    let at_rest = mean_code(&mut board, 0, 200).await;
    air.advance_to(board.device().time_s());

    parts
        .rig
        .position(&Orientation::face_up(BlockAxis::X, true))
        .await
        .unwrap();
    parts.chamber.set_setpoint(45.0, Some(5.0)).await.unwrap();
    // Three minutes of block time, the air following the block's clock.
    let mut x_up = 0.0;
    for _ in 0..9 {
        x_up = mean_code(&mut board, 0, 2000).await;
        air.advance_to(board.device().time_s());
    }
    let s = parts.chamber.status().await.unwrap();
    assert!(
        (air.snapshot().time_s - board.device().time_s()).abs() < 1e-9,
        "one clock"
    );
    assert_eq!(s.state, ChamberState::Ramping);
    assert!(
        s.air_c > 35.0 && s.air_c < 42.0,
        "5 °C/min for 3 min: {s:?}"
    );
    // +X up: the X accelerometer went from ≈ 0 g to ≈ +1 g.
    assert!(x_up - at_rest > 1e5, "{at_rest} → {x_up}");
    parts.rig.stop().await.unwrap();
    parts.chamber.stop().await.unwrap();
}

#[tokio::test]
async fn a_stuck_chamber_ramps_for_ever_below_its_setpoint() {
    let air = air();
    let (_server, mut host) = served(SimChamber::new(air.clone()).with_faults(ChamberFaults {
        heater_limit: Some(HeaterLimit {
            min_air_c: -30.0,
            max_air_c: 70.0,
        }),
        ..ChamberFaults::default()
    }))
    .await;
    host.set_setpoint(85.0, None).await.unwrap();
    air.advance_to(36_000.0);
    let s = host.status().await.unwrap();
    assert_eq!(s.state, ChamberState::Ramping);
    assert_eq!(s.setpoint_c, 85.0);
    assert!(s.air_c < 70.5, "{s:?}");
}
