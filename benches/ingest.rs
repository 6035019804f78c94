//! Ingest benchmark: decode a recorded byte stream of SAMPLES frames and accumulate
//! per-channel statistics, next to a bare scan of the same bytes, in the same run.
//!
//! Run with `cargo bench --bench ingest`. Prints MB/s and samples/s (median of 7 runs).
//! The stream is recorded from the simulated block: 8 channels of 24-bit codes at 1 kHz.

use std::hint::black_box;
use std::time::{Duration, Instant};

use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::{HostDecoder, Request, Response};
use strapcal_drivers::{InputSource, SerialNumber};
use strapcal_procedures::cycles::CycleAccumulator;

const SAMPLES: usize = 400_000;
const CHANNELS: usize = 8;
const REPEATS: usize = 7;

fn record() -> Vec<u8> {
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
    let mut bytes = Vec::with_capacity(SAMPLES * 60);
    for _ in 0..SAMPLES {
        let sample = device.next_sample().expect("streaming");
        Response::Samples(sample).write_frame(&mut bytes);
    }
    bytes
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

fn main() {
    let bytes = record();
    let mb = bytes.len() as f64 / 1e6;
    let volts_per_code = 10.24 / f64::from(1u32 << 23);

    // Bare scan: find every frame delimiter and sum the bytes (touches each byte once).
    let scan = time(|| {
        let mut zeros = 0u64;
        let mut sum = 0u64;
        for &b in black_box(&bytes) {
            zeros += u64::from(b == 0);
            sum = sum.wrapping_add(u64::from(b));
        }
        zeros ^ sum
    });

    // Decode only: frames → responses.
    let decode = time(|| {
        let mut decoder = HostDecoder::new();
        let mut out = Vec::with_capacity(4096);
        let mut n = 0u64;
        for chunk in bytes.chunks(16 * 1024) {
            decoder.push(chunk, &mut out);
            n += out.len() as u64;
            out.clear();
        }
        n
    });

    // Full ingest: decode, convert to volts, accumulate cycle means and Welford statistics.
    let ingest = time(|| {
        let mut decoder = HostDecoder::new();
        let mut out = Vec::with_capacity(4096);
        let mut acc = CycleAccumulator::new(CHANNELS, 100).expect("valid accumulator");
        let mut volts = [0.0f64; CHANNELS];
        for chunk in bytes.chunks(16 * 1024) {
            decoder.push(chunk, &mut out);
            for response in out.drain(..) {
                if let Response::Samples(sample) = response {
                    for (v, &code) in volts.iter_mut().zip(&sample.codes) {
                        *v = f64::from(code) * volts_per_code;
                    }
                    acc.push(&volts).expect("8 channels");
                }
            }
        }
        acc.complete_cycles() as u64
    });

    println!(
        "ingest benchmark: {SAMPLES} SAMPLES frames x {CHANNELS} channels, {mb:.2} MB, median of {REPEATS}"
    );
    for (name, t) in [
        ("bare scan", scan),
        ("decode", decode),
        ("decode + accumulate", ingest),
    ] {
        let s = t.as_secs_f64();
        println!(
            "{name:>20}: {:>9.3} ms  {:>8.1} MB/s  {:>12.0} samples/s",
            s * 1e3,
            mb / s,
            SAMPLES as f64 / s
        );
    }
}
