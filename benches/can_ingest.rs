//! CAN ingest benchmark: decode a recorded slcan text stream of TPDOs, rebuild sample sets
//! with the drivers' TPDO assembler, convert to volts and accumulate cycle statistics, next to
//! the frame rate a 1 Mbit/s CAN bus can carry at all.
//!
//! Run with `cargo bench --bench can_ingest`. Prints frames/s and sample sets/s on one core
//! (median of 7 runs). The stream is recorded from the simulated block with the drivers' own
//! encoders (`pdo::encode_set`, `SlcanLine::encode`): 8 channels of 24-bit codes, so 4 TPDOs
//! of 7 data bytes per sample set, as the block sends them to an slcan adapter.

use std::hint::black_box;
use std::time::{Duration, Instant};

use strapcal_drivers::can::CanFrame;
use strapcal_drivers::can::canopen::pdo::{TpdoAssembler, encode_set, tpdo_cob_id, tpdo_number};
use strapcal_drivers::can::slcan::{SlcanDecoder, SlcanLine};
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::Request;
use strapcal_drivers::{InputSource, SerialNumber};
use strapcal_procedures::cycles::CycleAccumulator;

const SETS: usize = 200_000;
const CHANNELS: usize = 8;
const NODE: u8 = 5;
const REPEATS: usize = 7;
/// Data bytes of each TPDO here (counter + two INTEGER24 codes).
const DLC: u32 = 7;

fn record() -> (Vec<CanFrame>, Vec<u8>) {
    let spec = BlockSpec::random(7, SerialNumber::parse("BENCH-1").expect("valid serial"));
    let mut device = SimDevice::new(spec);
    let _ = device.handle(Request::Configure {
        sample_rate_hz: 1000,
        channel_mask: 0xFF,
    });
    let _ = device.handle(Request::SetInput {
        channel_mask: 0xFF,
        input: InputSource::Zero,
    });
    let _ = device.handle(Request::StartStream);
    let mut frames = Vec::with_capacity(SETS * 4);
    let mut text = Vec::with_capacity(SETS * 4 * 21);
    for set in 0..SETS {
        let sample = device.next_sample().expect("streaming");
        for (k, data) in encode_set(set as u8, &sample.codes) {
            let frame = CanFrame::standard(tpdo_cob_id(k, NODE), &data).expect("valid TPDO");
            SlcanLine::Frame(frame).encode(&mut text);
            frames.push(frame);
        }
    }
    (frames, text)
}

fn median(mut times: Vec<Duration>) -> Duration {
    times.sort();
    times[times.len() / 2]
}

fn time<F: FnMut() -> u64>(mut f: F) -> Duration {
    let mut times = Vec::with_capacity(REPEATS);
    for _ in 0..REPEATS {
        let start = Instant::now();
        black_box(f());
        times.push(start.elapsed());
    }
    median(times)
}

/// Assembles one frame into `acc`; returns whether it completed a sample set.
fn ingest(
    frame: &CanFrame,
    assembler: &mut TpdoAssembler,
    acc: &mut CycleAccumulator,
    volts: &mut [f64; CHANNELS],
    volts_per_code: f64,
) -> bool {
    let Some(k) = tpdo_number(frame.id().raw(), NODE) else {
        return false;
    };
    match assembler.push(k, frame.data()) {
        Ok(Some(codes)) => {
            for (v, &code) in volts.iter_mut().zip(&codes) {
                *v = f64::from(code) * volts_per_code;
            }
            acc.push(volts.as_slice()).expect("8 channels");
            true
        }
        Ok(None) => false,
        Err(e) => panic!("recorded stream lost a frame: {e:?}"),
    }
}

fn main() {
    let (frames, text) = record();
    let n_frames = frames.len();
    let mb = text.len() as f64 / 1e6;
    let volts_per_code = 10.24 / f64::from(1u32 << 23);

    // slcan text → frames only.
    let decode = time(|| {
        let mut decoder = SlcanDecoder::new();
        let mut lines = Vec::with_capacity(4096);
        let mut n = 0u64;
        for chunk in text.chunks(16 * 1024) {
            decoder.push(chunk, &mut lines);
            n += lines
                .iter()
                .filter(|l| matches!(l, Ok(SlcanLine::Frame(_))))
                .count() as u64;
            lines.clear();
        }
        assert_eq!(n as usize, n_frames);
        n
    });

    // Frames (as a SocketCAN or simulated bus delivers them) → sets → volts → accumulator.
    let assemble = time(|| {
        let mut assembler = TpdoAssembler::new(CHANNELS);
        let mut acc = CycleAccumulator::new(CHANNELS, 100).expect("valid accumulator");
        let mut volts = [0.0f64; CHANNELS];
        let mut sets = 0u64;
        for frame in &frames {
            sets += u64::from(ingest(
                frame,
                &mut assembler,
                &mut acc,
                &mut volts,
                volts_per_code,
            ));
        }
        assert_eq!(sets as usize, SETS);
        acc.complete_cycles() as u64
    });

    // The whole slcan path: text → frames → sets → volts → accumulator.
    let full = time(|| {
        let mut decoder = SlcanDecoder::new();
        let mut lines = Vec::with_capacity(4096);
        let mut assembler = TpdoAssembler::new(CHANNELS);
        let mut acc = CycleAccumulator::new(CHANNELS, 100).expect("valid accumulator");
        let mut volts = [0.0f64; CHANNELS];
        let mut sets = 0u64;
        for chunk in text.chunks(16 * 1024) {
            decoder.push(chunk, &mut lines);
            for line in lines.drain(..) {
                if let Ok(SlcanLine::Frame(frame)) = line {
                    sets += u64::from(ingest(
                        &frame,
                        &mut assembler,
                        &mut acc,
                        &mut volts,
                        volts_per_code,
                    ));
                }
            }
        }
        assert_eq!(sets as usize, SETS);
        acc.complete_cycles() as u64
    });

    // Bus limit: a standard data frame with DLC d is 47 + 8d bits, plus at most
    // ⌊(34 + 8d − 1) / 4⌋ stuff bits (docs/protocol.md §9.5).
    let bits = 47 + 8 * DLC;
    let stuffed = bits + (34 + 8 * DLC - 1) / 4;
    let bus_frames_worst = 1e6 / f64::from(stuffed);
    let bus_frames_best = 1e6 / f64::from(bits);
    let tpdos_per_set = CHANNELS.div_ceil(2) as f64;

    println!(
        "CAN ingest benchmark: {SETS} sample sets x {CHANNELS} channels = {n_frames} TPDOs (DLC {DLC}), {mb:.2} MB of slcan text, median of {REPEATS}, one core"
    );
    for (name, t) in [
        ("slcan decode", decode),
        ("assemble + accumulate", assemble),
        ("slcan → accumulate", full),
    ] {
        let s = t.as_secs_f64();
        println!(
            "{name:>22}: {:>9.3} ms  {:>12.0} frames/s  {:>11.0} sample sets/s  ({:.0}x the 1 Mbit/s bus, worst-case stuffing)",
            s * 1e3,
            n_frames as f64 / s,
            SETS as f64 / s,
            n_frames as f64 / s / bus_frames_worst
        );
    }
    println!(
        "1 Mbit/s bus limit, 100 % load: {stuffed} bits/frame with worst-case stuffing = {bus_frames_worst:.0} frames/s = {:.0} sample sets/s; {bits} bits unstuffed = {bus_frames_best:.0} frames/s = {:.0} sets/s",
        bus_frames_worst / tpdos_per_set,
        bus_frames_best / tpdos_per_set
    );
}
