//! `socketcan-check`: proves the Linux SocketCAN kernel path on a virtual CAN interface.
//!
//! Built statically and run as the payload of the QEMU harness
//! (`scripts/qemu-socketcan/run.sh`, see `docs/socketcan-qemu.md`), inside a Debian kernel
//! that has the `can`, `can-dev`, `can-raw` and `vcan` modules loaded. It can also run on any
//! Linux host with those modules (as root, or with an existing, up `vcan` interface).
//!
//! What it does, in order:
//!
//! 1. creates the interface (default `vcan0`, or the first argument) through netlink
//!    (`socketcan::CanInterface::create_vcan`) unless it exists, and brings it up;
//! 2. opens two raw CAN sockets on it (tokio, through `socketcan::tokio`) — vcan loops every
//!    frame back locally, so a frame written on one socket is read on the other;
//! 3. runs the checks below, printing one `CHECK name ... ok` / `... FAILED: why` line each;
//! 4. runs strapcal's own SocketCAN transport against the simulated CANopen block on the same
//!    interface ([`strapcal_path`]) and prints the closing `socketcan-check: N passed, N failed`.
//!
//! Exit code: 0 only if every check passed, 1 if any failed, 2 if the setup (interface or
//! sockets) failed before any check could run.

mod strapcal_path;

use std::future::Future;
use std::pin::Pin;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use socketcan::id::{CAN_EFF_FLAG, CAN_ERR_MASK, CAN_RTR_FLAG, CAN_SFF_MASK};
use socketcan::tokio::CanSocket;
use socketcan::{
    CanFilter, CanFrame, CanInterface, EmbeddedFrame, ExtendedId, Frame, Id, SocketOptions,
    StandardId,
};

/// How long a frame that must arrive may take (generous: the harness runs under software
/// emulation on a shared machine).
const ARRIVE: Duration = Duration::from_secs(2);
/// How long to wait to be sure that a frame that must not arrive does not.
const SILENCE: Duration = Duration::from_millis(200);
/// Frames in the burst check.
const BURST: u32 = 10_000;
/// Frames in flight at most during the burst: well under what one socket's default receive
/// buffer holds, so a loss is a kernel or library fault, not our overrun.
const WINDOW: u32 = 64;

/// Outcome of one check: `Err` carries the reason it failed.
type CheckResult = Result<(), String>;
/// A check: borrows the two sockets, runs asynchronously.
type Check = for<'a> fn(&'a Pair) -> Pin<Box<dyn Future<Output = CheckResult> + 'a>>;

/// Two raw CAN sockets on the same interface: `tx` writes, `rx` reads.
struct Pair {
    /// The writing socket.
    tx: CanSocket,
    /// The reading socket.
    rx: CanSocket,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let ifname = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "vcan0".to_owned());
    println!("socketcan-check: interface {ifname}");
    let pair = match setup(&ifname) {
        Ok(pair) => pair,
        Err(why) => {
            println!("socketcan-check: setup FAILED: {why}");
            return ExitCode::from(2);
        }
    };

    // First the kernel path with the socketcan crate alone, then strapcal's transport.
    let checks: &[(&str, Check)] = &[
        ("standard frames, 0-8 byte payloads", |p| {
            Box::pin(check_standard(p))
        }),
        ("extended frames, 0-8 byte payloads", |p| {
            Box::pin(check_extended(p))
        }),
        ("remote (RTR) frames", |p| Box::pin(check_rtr(p))),
        ("sender does not read its own frames", |p| {
            Box::pin(check_no_own(p))
        }),
        ("receive filter", |p| Box::pin(check_filter(p))),
        ("error-frame mask", |p| Box::pin(check_error_mask(p))),
        ("burst, no loss, in order", |p| Box::pin(check_burst(p))),
    ];

    let (mut passed, mut failed) = (0u32, 0u32);
    for (name, check) in checks {
        match check(&pair).await {
            Ok(()) => {
                passed += 1;
                println!("CHECK {name} ... ok");
            }
            Err(why) => {
                failed += 1;
                println!("CHECK {name} ... FAILED: {why}");
            }
        }
    }
    // strapcal's own SocketCAN transport against the simulated block (strapcal_path.rs).
    let name = "strapcal SocketCAN transport vs the simulated CANopen block";
    match strapcal_path::check(&ifname).await {
        Ok(()) => {
            passed += 1;
            println!("CHECK {name} ... ok");
        }
        Err(why) => {
            failed += 1;
            println!("CHECK {name} ... FAILED: {why}");
        }
    }
    println!("socketcan-check: {passed} passed, {failed} failed");
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// Creates (unless present) and brings up the interface, and opens the two sockets.
fn setup(ifname: &str) -> Result<Pair, String> {
    let iface = match CanInterface::open(ifname) {
        Ok(iface) => {
            println!("socketcan-check: {ifname} exists, using it");
            iface
        }
        Err(_) => {
            let iface = CanInterface::create_vcan(ifname, None)
                .map_err(|e| format!("creating {ifname} through netlink: {e}"))?;
            println!("socketcan-check: created {ifname} through netlink");
            iface
        }
    };
    iface
        .bring_up()
        .map_err(|e| format!("bringing {ifname} up: {e}"))?;
    let details = iface
        .details()
        .map_err(|e| format!("reading {ifname}'s details: {e}"))?;
    if !details.is_up {
        return Err(format!("{ifname} is not up after bring_up"));
    }
    println!(
        "socketcan-check: {ifname} is up (index {}, mtu {:?})",
        details.index, details.mtu
    );
    let open = |role: &str| {
        CanSocket::open(ifname).map_err(|e| format!("opening the {role} socket on {ifname}: {e}"))
    };
    Ok(Pair {
        tx: open("tx")?,
        rx: open("rx")?,
    })
}

/// A standard (11-bit) identifier.
fn std_id(raw: u16) -> Id {
    Id::Standard(StandardId::new(raw).expect("identifier fits 11 bits"))
}

/// An extended (29-bit) identifier.
fn ext_id(raw: u32) -> Id {
    Id::Extended(ExtendedId::new(raw).expect("identifier fits 29 bits"))
}

/// A data frame; the payload is at most 8 bytes.
fn data_frame(id: Id, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).expect("payload of at most 8 bytes")
}

/// One line describing a frame, for failure messages.
fn describe(frame: &CanFrame) -> String {
    let kind = match frame {
        CanFrame::Data(_) => "data",
        CanFrame::Remote(_) => "remote",
        CanFrame::Error(_) => "error",
    };
    format!(
        "{kind} id_word={:#010x} dlc={} data={:02x?}",
        frame.id_word(),
        frame.dlc(),
        frame.data()
    )
}

/// Reads one frame on `sock`, failing after [`ARRIVE`].
async fn read_one(sock: &CanSocket, what: &str) -> Result<CanFrame, String> {
    match tokio::time::timeout(ARRIVE, sock.read_frame()).await {
        Ok(Ok(frame)) => Ok(frame),
        Ok(Err(e)) => Err(format!("reading {what}: {e}")),
        Err(_) => Err(format!("{what} did not arrive within {ARRIVE:?}")),
    }
}

/// Fails if a frame arrives on `sock` within [`SILENCE`].
async fn expect_silence(sock: &CanSocket, what: &str) -> CheckResult {
    match tokio::time::timeout(SILENCE, sock.read_frame()).await {
        Err(_) => Ok(()),
        Ok(Ok(frame)) => Err(format!("{what}: unexpected {}", describe(&frame))),
        Ok(Err(e)) => Err(format!("{what}: read error {e}")),
    }
}

/// Writes `frame` on the tx socket.
async fn send(pair: &Pair, frame: &CanFrame) -> CheckResult {
    pair.tx
        .write_frame(*frame)
        .await
        .map_err(|e| format!("writing {}: {e}", describe(frame)))
}

/// Writes `frame` on tx and checks that rx reads the same identifier (with its flags), length
/// and payload.
async fn round_trip(pair: &Pair, frame: &CanFrame) -> CheckResult {
    send(pair, frame).await?;
    let got = read_one(&pair.rx, &describe(frame)).await?;
    let same = got.id_word() == frame.id_word()
        && got.dlc() == frame.dlc()
        && got.is_remote_frame() == frame.is_remote_frame()
        && got.is_extended() == frame.is_extended()
        && (frame.is_remote_frame() || got.data() == frame.data());
    if same {
        Ok(())
    } else {
        Err(format!("sent {}, read {}", describe(frame), describe(&got)))
    }
}

/// Payload of `len` bytes derived from `seed`.
fn payload(seed: u8, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| seed.wrapping_mul(31).wrapping_add(i as u8 * 17))
        .collect()
}

/// Standard frames with every payload length, at both ends of the identifier range.
async fn check_standard(pair: &Pair) -> CheckResult {
    for (len, raw) in (0..=8).zip([
        0x000, 0x001, 0x123, 0x2AA, 0x555, 0x700, 0x7EF, 0x7FE, 0x7FF,
    ]) {
        round_trip(pair, &data_frame(std_id(raw), &payload(len as u8, len))).await?;
    }
    Ok(())
}

/// Extended frames with every payload length, including identifiers that would fit 11 bits
/// (the EFF flag, not the value, makes them extended).
async fn check_extended(pair: &Pair) -> CheckResult {
    let ids = [
        0x0000_0000,
        0x0000_0123,
        0x0000_07FF,
        0x0000_0800,
        0x0123_4567,
        0x0ABC_DEF0,
        0x1555_5555,
        0x1FFF_FFFE,
        0x1FFF_FFFF,
    ];
    for (len, raw) in (0..=8).zip(ids) {
        let frame = data_frame(ext_id(raw), &payload(0x80 | len as u8, len));
        round_trip(pair, &frame).await?;
        if frame.id_word() & CAN_EFF_FLAG == 0 {
            return Err(format!("{} lacks the EFF flag", describe(&frame)));
        }
    }
    Ok(())
}

/// Remote frames, standard and extended, with several requested lengths.
async fn check_rtr(pair: &Pair) -> CheckResult {
    for dlc in [0usize, 1, 4, 8] {
        for id in [std_id(0x601), ext_id(0x18DA_F110)] {
            let frame = CanFrame::new_remote(id, dlc).expect("remote frame with dlc <= 8");
            if frame.id_word() & CAN_RTR_FLAG == 0 {
                return Err(format!("{} lacks the RTR flag", describe(&frame)));
            }
            round_trip(pair, &frame).await?;
        }
    }
    Ok(())
}

/// The writing socket does not read back what it wrote (CAN_RAW_RECV_OWN_MSGS is off by
/// default), while the other socket does.
async fn check_no_own(pair: &Pair) -> CheckResult {
    round_trip(pair, &data_frame(std_id(0x42), &[1, 2, 3])).await?;
    expect_silence(&pair.tx, "the tx socket read a frame").await
}

/// A filter for standard identifier 0x123 (data frames only) lets exactly that through:
/// not its neighbours, not the extended frame with the same value, not a remote frame.
async fn check_filter(pair: &Pair) -> CheckResult {
    let filter = CanFilter::new(0x123, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG);
    pair.rx
        .set_filters(&[filter])
        .map_err(|e| format!("setting the filter: {e}"))?;
    let result = async {
        let wanted = data_frame(std_id(0x123), &[0xCA, 0xFE]);
        let rejected = [
            data_frame(std_id(0x122), &[1]),
            data_frame(std_id(0x124), &[2]),
            data_frame(ext_id(0x123), &[3]),
            CanFrame::new_remote(std_id(0x123), 2).expect("remote frame"),
            data_frame(std_id(0x523), &[4]),
        ];
        for frame in &rejected {
            send(pair, frame).await?;
        }
        round_trip(pair, &wanted).await?;
        expect_silence(&pair.rx, "a filtered-out frame passed").await
    }
    .await;
    pair.rx
        .set_filter_accept_all()
        .map_err(|e| format!("clearing the filter: {e}"))?;
    result?;
    // With the filter gone, everything passes again.
    round_trip(pair, &data_frame(ext_id(0x123), &[5])).await
}

/// Setting the error-frame mask (all error classes) is accepted and reads back, and so does
/// clearing it; vcan raises no bus errors, so no error frame may arrive meanwhile.
async fn check_error_mask(pair: &Pair) -> CheckResult {
    for mask in [CAN_ERR_MASK, 0] {
        pair.rx
            .set_error_filter(mask)
            .map_err(|e| format!("setting error mask {mask:#x}: {e}"))?;
        let back = pair
            .rx
            .error_filter()
            .map_err(|e| format!("reading the error mask back: {e}"))?;
        if back != mask {
            return Err(format!("set error mask {mask:#x}, read back {back:#x}"));
        }
        if mask != 0 {
            expect_silence(&pair.rx, "an error frame arrived on vcan").await?;
        }
    }
    Ok(())
}

/// Frame number `seq` of the burst: alternating standard and extended identifiers, the
/// sequence number in the first 4 bytes, 4 to 8 bytes in all.
fn burst_frame(seq: u32) -> CanFrame {
    let id = if seq.is_multiple_of(2) {
        std_id((seq % 0x800) as u16)
    } else {
        ext_id(seq.wrapping_mul(2_654_435_761) & 0x1FFF_FFFF)
    };
    let mut data = seq.to_le_bytes().to_vec();
    data.extend(payload(seq as u8, (seq % 5) as usize));
    data_frame(id, &data)
}

/// [`BURST`] frames with at most [`WINDOW`] in flight: every one arrives, in order, intact.
async fn check_burst(pair: &Pair) -> CheckResult {
    let start = Instant::now();
    let (mut sent, mut received) = (0u32, 0u32);
    while received < BURST {
        while sent < BURST && sent - received < WINDOW {
            send(pair, &burst_frame(sent)).await?;
            sent += 1;
        }
        let got = read_one(&pair.rx, &format!("burst frame {received}")).await?;
        let want = burst_frame(received);
        if got.id_word() != want.id_word() || got.data() != want.data() {
            let seq = got
                .data()
                .get(..4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
            return Err(format!(
                "expected burst frame {received}, read {} (sequence field {seq:?})",
                describe(&got)
            ));
        }
        received += 1;
    }
    let elapsed = start.elapsed();
    expect_silence(&pair.rx, "a frame after the burst").await?;
    println!(
        "socketcan-check: burst of {BURST} frames in {:.3} s ({:.0} frames/s, emulated CPU)",
        elapsed.as_secs_f64(),
        f64::from(BURST) / elapsed.as_secs_f64()
    );
    Ok(())
}
