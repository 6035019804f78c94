//! Fuzz bodies of the positioner line protocol (`docs/rig.md` §3), both sides: the
//! station's `SerialRig` reading arbitrary reply bytes, and the simulated positioner
//! (`SimPositioner`, `serve_lines`) reading arbitrary command bytes.
//!
//! Shared by `fuzz/fuzz_targets/positioner_{host,device}.rs` and
//! `drivers/tests/fuzz_replay.rs`. Host invariants: every command ends in `Ok` or an error of
//! a protocol kind (Timeout, Nack, Protocol, Disconnected) whose message names the port, and
//! what the host writes is protocol lines. Device invariants: one reply per command line, and
//! every reply is a printable-ASCII §3 line.

use std::cell::RefCell;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use strapcal_drivers::mock::SimPositioner;
use strapcal_drivers::mock::positioner::serve_lines;
use strapcal_drivers::rig::BlockAxis;
use strapcal_drivers::rig::{SerialRig, SerialRigSettings};
use strapcal_drivers::{ErrorKind, Orientation, RateCommand, Rig};
use tokio::io::{AsyncReadExt, AsyncWriteExt, duplex};
use tokio::runtime::Runtime;

const PORT: &str = "fuzz:positioner";

thread_local! {
    static RUNTIME: RefCell<Runtime> = RefCell::new(
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime"),
    );
}

fn block_on<F: Future>(future: F) -> F::Output {
    RUNTIME.with(|rt| rt.borrow().block_on(future))
}

/// Whether `bytes` are CR LF lines of printable ASCII (tab allowed), each non-empty.
fn protocol_lines(bytes: &[u8]) -> bool {
    let Some(body) = bytes.strip_suffix(b"\r\n") else {
        return bytes.is_empty();
    };
    body.split(|&b| b == b'\n').all(|line| {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        !line.is_empty()
            && line
                .iter()
                .all(|&b| b == b'\t' || (0x20..0x7F).contains(&b))
    })
}

/// The host (`SerialRig`) against arbitrary reply bytes. Input: `[commands, replies…]`;
/// each 3-bit group of `commands` picks one of the six host operations (4 operations).
pub fn host(data: &[u8]) {
    let Some((&commands, replies)) = data.split_first() else {
        return;
    };
    block_on(async {
        let (rig_end, mut far_end) = duplex(1 << 16);
        far_end.write_all(replies).await.expect("fill the replies");
        far_end.shutdown().await.expect("end of replies");
        let settings = SerialRigSettings {
            answer_timeout: Duration::from_secs(5),
            settle_timeout: Duration::from_secs(5),
            ..SerialRigSettings::default()
        };
        let mut rig = SerialRig::new(rig_end, PORT, settings);
        for op in 0..4 {
            let outcome = match (commands >> (2 * op)) & 3 {
                0 => rig.identify().await.map(|id| {
                    assert!(!id.is_empty() && id.is_ascii(), "identification {id:?}");
                }),
                1 => rig.status().await.map(drop),
                2 => rig.move_to(&Orientation::z_up_x_north()).await,
                _ => match RateCommand::new(BlockAxis::Z, 0.5) {
                    Ok(rate) => rig.set_rate(&rate).await,
                    Err(e) => panic!("rate command: {e}"),
                },
            };
            if let Err(e) = outcome {
                assert!(
                    matches!(
                        e.kind(),
                        ErrorKind::Timeout
                            | ErrorKind::Nack
                            | ErrorKind::Protocol
                            | ErrorKind::Disconnected
                    ),
                    "{e}"
                );
                assert!(
                    e.message().contains(PORT),
                    "error does not name the port: {e}"
                );
            }
        }
        let _ = rig.stop().await;
        let _ = rig.wait_settled().await;
        drop(rig);
        let mut sent = Vec::new();
        far_end.read_to_end(&mut sent).await.expect("host lines");
        assert!(protocol_lines(&sent), "the host wrote {sent:?}");
    });
}

/// The simulated positioner against arbitrary command bytes: line by line through the
/// interpreter, then as a stream through `serve_lines`.
pub fn device(data: &[u8]) {
    let mut positioner = SimPositioner::new();
    for line in data.split(|&b| b == b'\n') {
        let replies = positioner.handle_line(&String::from_utf8_lossy(line));
        assert_eq!(replies.len(), 1, "one reply per command line");
        let wire = format!("{}\r\n", replies[0]);
        assert!(protocol_lines(wire.as_bytes()), "reply {wire:?}");
    }

    block_on(async {
        let (device_end, mut host_end) = duplex(1 << 20);
        let server = serve_lines(Arc::new(Mutex::new(SimPositioner::new())), device_end);
        host_end.write_all(data).await.expect("send the commands");
        host_end.shutdown().await.expect("end of commands");
        let mut replies = Vec::new();
        let (served, read) = tokio::join!(server, host_end.read_to_end(&mut replies));
        served.expect("serve_lines");
        read.expect("replies");
        assert!(protocol_lines(&replies), "replies {replies:?}");
        let lines = replies
            .split(|&b| b == b'\n')
            .filter(|l| !l.is_empty())
            .count();
        assert!(
            lines >= usize::from(!data.is_empty()),
            "no reply to {data:?}"
        );
    });
}
