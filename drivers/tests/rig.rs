//! The three rigs: operator prompts answered through a pipe, the serial positioner against
//! the simulated positioner (over a real pty and in-process), and (in `rig/sim_block.rs`)
//! the simulated rig moving the simulated block so its accelerometer and gyro channels read
//! what they should; (in `rig/protocol.rs` and `rig/prompts.rs`) the protocol's states and
//! the prompts' texts as `docs/rig.md` states them. One test binary.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use strapcal_drivers::mock::positioner::{PositionerFaults, serve_lines};
use strapcal_drivers::mock::{BlockSpec, PtyPositionerServer, SimPositioner};
use strapcal_drivers::rig::{
    BlockAxis, Orientation, PromptRig, RateCommand, Rig, RigStatus, SerialRig, SerialRigSettings,
    open_serial_rig,
};
use strapcal_drivers::transport::LinkSettings;
use strapcal_drivers::{ErrorKind, SerialNumber};
use tokio::io::{AsyncReadExt, AsyncWriteExt, BufReader, DuplexStream};

fn spec(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, SerialNumber::parse(&format!("RIG-{seed}")).unwrap())
}

fn quick_link() -> LinkSettings {
    LinkSettings {
        answer_timeout: Duration::from_millis(500),
        sample_timeout: Duration::from_millis(1000),
        retries: 1,
    }
}

fn quick_rig() -> SerialRigSettings {
    SerialRigSettings {
        baud: 115_200,
        answer_timeout: Duration::from_millis(300),
        settle_timeout: Duration::from_millis(500),
    }
}

/// Asserts that `result` failed with `kind` and a message containing each of `words`.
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

// ---------------------------------------------------------------------------------------
// Operator prompts

/// Plays the operator: reads each prompt up to its question and answers the next line of
/// `script`; returns the transcript of the prompts it saw.
async fn operator(
    mut prompts: DuplexStream,
    mut answers: DuplexStream,
    script: Vec<&'static str>,
) -> String {
    let mut transcript = String::new();
    let mut buf = [0u8; 1024];
    for answer in script {
        let seen = transcript.len();
        loop {
            let pending = &transcript[seen..];
            if pending.ends_with("aborts): ") || pending.ends_with("abort: ") {
                break;
            }
            let n = prompts.read(&mut buf).await.unwrap();
            assert!(
                n > 0,
                "prompt stream closed; transcript so far:\n{transcript}"
            );
            transcript.push_str(std::str::from_utf8(&buf[..n]).unwrap());
        }
        answers.write_all(answer.as_bytes()).await.unwrap();
    }
    transcript
}

type PipeRig = PromptRig<BufReader<DuplexStream>, DuplexStream>;

fn prompt_rig(script: Vec<&'static str>) -> (PipeRig, tokio::task::JoinHandle<String>) {
    let (prompts_rig, prompts_operator) = tokio::io::duplex(64 * 1024);
    let (answers_operator, answers_rig) = tokio::io::duplex(64 * 1024);
    let rig = PromptRig::new(BufReader::new(answers_rig), prompts_rig, "prompt:test");
    let task = tokio::spawn(operator(prompts_operator, answers_operator, script));
    (rig, task)
}

#[tokio::test]
async fn prompt_rig_tells_the_operator_what_to_do_and_waits_for_enter() {
    let (mut rig, operator) = prompt_rig(vec!["\n", "what?\n", "\r\n", "\n"]);
    rig.position(&Orientation::face_up(BlockAxis::X, true))
        .await
        .unwrap();
    let rate = RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap();
    rig.rotate(&rate).await.unwrap();
    rig.stop().await.unwrap();
    let transcript = operator.await.unwrap();
    for expected in [
        "Press Enter when the block rests with +X up, Y east (a + Enter aborts): ",
        "pitch 90.0000°",
        "+10.000 °/s about block Z",
        // The answer "what?" is neither Enter nor abort: asked again.
        "Press Enter to confirm, or a + Enter to abort: ",
        "Stop the table.",
    ] {
        assert!(
            transcript.contains(expected),
            "{expected:?} in {transcript}"
        );
    }
    assert_eq!(rig.describe(), "prompt:test");
}

#[tokio::test]
async fn prompt_rig_abort_and_closed_input_are_clear_errors() {
    let (mut rig, operator) = prompt_rig(vec!["a\n"]);
    let aborted = rig.move_to(&Orientation::z_up_x_north()).await;
    let words = ["aborted by the operator", "+Z up, X north"];
    assert_err(aborted, ErrorKind::Aborted, &words);
    operator.await.unwrap();

    // The operator's side closes (Ctrl-D): Disconnected, naming what was awaited.
    let (prompts_rig, _prompts_operator) = tokio::io::duplex(64 * 1024);
    let (answers_operator, answers_rig) = tokio::io::duplex(64);
    drop(answers_operator);
    let mut rig = PromptRig::new(BufReader::new(answers_rig), prompts_rig, "prompt:test");
    let closed = rig.stop().await;
    assert_err(closed, ErrorKind::Disconnected, &["operator input closed"]);
}

// ---------------------------------------------------------------------------------------
// Serial positioner

#[tokio::test]
async fn serial_rig_drives_the_simulated_positioner_over_a_pty() {
    let server = PtyPositionerServer::start(SimPositioner::new()).unwrap();
    let mut rig = open_serial_rig(server.path(), &quick_rig()).await.unwrap();
    assert_eq!(rig.identify().await.unwrap(), "strapcal-sim-positioner 1.0");
    let target = Orientation::from_euler_zyx_deg(12.5, -30.0, 200.0).unwrap();
    rig.move_to(&target).await.unwrap();
    assert_eq!(rig.status().await.unwrap(), RigStatus::Moving);
    assert_eq!(rig.status().await.unwrap(), RigStatus::Settled);
    let x_up = Orientation::face_up(BlockAxis::X, true);
    rig.position(&x_up).await.unwrap();
    rig.rotate(&RateCommand::new(BlockAxis::X, -0.5).unwrap())
        .await
        .unwrap();
    assert_eq!(
        rig.status().await.unwrap(),
        RigStatus::Turning {
            axis: BlockAxis::X,
            rate_deg_s: -28.64789
        }
    );
    server.with_positioner(|p| {
        assert!(p.orientation().max_difference(&x_up) < 1e-6);
        let rate = p.rate().unwrap();
        assert_eq!(rate.axis, BlockAxis::X);
        assert!((rate.rate_rad_s + 0.5).abs() < 1e-7);
    });
    rig.stop().await.unwrap();
    rig.wait_settled().await.unwrap();
    assert!(
        rig.describe().starts_with("serial:/dev/"),
        "{}",
        rig.describe()
    );
    let log = server.with_positioner(|p| p.log().to_vec());
    // The check at connect, then identify's own.
    assert_eq!(log[..2], ["ID?", "ID?"]);
    assert_eq!(log[2], "POS 12.500000 -30.000000 -160.000000");
    assert!(log.iter().any(|l| l == "RATE X -28.647890"), "{log:?}");
    assert!(log.iter().any(|l| l == "WAIT 500"), "{log:?}");
}

/// A serial rig talking to `positioner` over an in-process pipe.
fn piped(positioner: SimPositioner) -> SerialRig<DuplexStream> {
    let (host, device) = tokio::io::duplex(4096);
    tokio::spawn(serve_lines(Arc::new(Mutex::new(positioner)), device));
    SerialRig::new(host, "pipe:positioner", quick_rig())
}

fn faulty(set: impl FnOnce(&mut PositionerFaults)) -> SimPositioner {
    let mut faults = PositionerFaults::default();
    set(&mut faults);
    SimPositioner::new().with_faults(faults)
}

#[tokio::test]
async fn malformed_replies_are_protocol_errors_naming_the_command() {
    let yes = || piped(faulty(|f| f.reply_with = Some("YES".into())));
    let o = Orientation::z_up_x_north();
    let moved = yes().move_to(&o).await;
    assert_err(moved, ErrorKind::Protocol, &["`POS 180.000000 ", "\"YES\""]);
    let mut rig = yes();
    let status = rig.status().await;
    assert_err(status, ErrorKind::Protocol, &["`STATUS?`", "STATUS MOVING"]);
    // It never answers ID? properly either, so the rig cannot resynchronise.
    assert_err(rig.stop().await, ErrorKind::Timeout, &["resynchronising"]);
    let mut rig = piped(faulty(|f| f.reply_with = Some("ERR bad".into())));
    assert_err(
        rig.stop().await,
        ErrorKind::Protocol,
        &["`STOP`", "ERR <code> <text>"],
    );
}

#[tokio::test]
async fn after_a_stray_line_the_rig_resynchronises() {
    // A spurious OK after the first reply: the next command reads it and fails, the one
    // after resynchronises (ID? handshake) and gets its own answer.
    let mut rig = piped(faulty(|f| f.extra_line = Some("OK".into())));
    rig.move_to(&Orientation::z_up_x_north()).await.unwrap();
    assert_err(
        rig.status().await,
        ErrorKind::Protocol,
        &["`STATUS?`", "\"OK\""],
    );
    assert_eq!(rig.status().await.unwrap(), RigStatus::Settled);
    rig.stop().await.unwrap();
}

#[tokio::test]
async fn refusals_and_motor_faults_are_nacks_with_the_code() {
    let mut rig = piped(SimPositioner::new());
    let fast = RateCommand::new(BlockAxis::Z, 100.0).unwrap();
    assert_err(
        rig.set_rate(&fast).await,
        ErrorKind::Nack,
        &["refused `RATE Z", "ERR 4"],
    );
    let mut rig = piped(faulty(|f| f.motor_fault = Some(5)));
    assert_eq!(rig.status().await.unwrap(), RigStatus::Error(5));
    let o = Orientation::z_up_x_north();
    assert_err(
        rig.position(&o).await,
        ErrorKind::Nack,
        &["refused `POS 180.000000 ", "ERR 5"],
    );
    assert_err(
        rig.wait_settled().await,
        ErrorKind::Nack,
        &["`WAIT 500`", "ERR 5"],
    );
}

#[tokio::test]
async fn a_silent_positioner_times_out_naming_the_command() {
    let server = PtyPositionerServer::start(faulty(|f| f.silent = true)).unwrap();
    let err = open_serial_rig(server.path(), &quick_rig()).await;
    assert!(err.as_ref().is_err_and(|e| e.is_retryable()));
    assert_err(
        err,
        ErrorKind::Timeout,
        &["did not answer `ID?` within 300 ms"],
    );
    let mut rig = piped(faulty(|f| f.silent = true));
    assert_err(rig.stop().await, ErrorKind::Timeout, &["`STOP`"]);
}

// ---------------------------------------------------------------------------------------
// The simulated rig and the simulated block: tests/rig/sim_block.rs

mod rig {
    mod prompts;
    mod protocol;
    mod sim_block;
}
