//! `strapcal allan` against allantools: the whole command on 10⁷ samples against
//! `allantools.oadev` (2024.6, the interop venv's) on the same data, run alternately.
//!
//! Run with `cargo bench --bench allan_vs_allantools -- [--samples N] [--repeats K]
//! [--seven-peer]`. The bench builds `target/release/strapcal` (`cargo build --release`),
//! writes a recording of N samples (default 10⁷: white noise plus a random walk, seeded) as
//! a one-column CSV, as the fourth column `gz` of a seven-column CSV, and as a `.npy` array
//! (the same f64 values: the CSV holds their shortest round-trip text), then runs K times
//! (default 5), in turn:
//!
//! * `strapcal allan --input one.csv --rate R --format json` (the whole command: parse,
//!   sums, Allan and Hadamard octave grids, intervals, terms fit, output);
//! * Python (a): `np.loadtxt` of the CSV + `allantools.oadev(y, rate=R, data_type="freq",
//!   taus="octave")`, the whole interpreter timed from here;
//! * Python (b): `allantools.oadev` alone on the array already in memory (`np.load` of the
//!   `.npy` first; timed inside the script with `time.perf_counter`);
//! * `strapcal allan --input seven.csv --column gz` (and with `--seven-peer` Python (a) on
//!   that column, `usecols=3`).
//!
//! It prints the medians, the ratios, peak RSS (strapcal's own `VmHWM`, Python's
//! `ru_maxrss`), strapcal's phases (`STRAPCAL_TIMINGS`), the read-once floor (`cat FILE >
//! /dev/null`, `wc -l FILE`) and the memory bandwidth of this machine (summing a 400 MB
//! array, one thread and all), and checks that allantools' deviation equals strapcal's at
//! every τ to 1e-9 relative (same data, same grid). The load average is printed first: on
//! a shared machine other builds slow every line alike.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

const RATE_HZ: f64 = 100.0;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn flag<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// White noise of 1 mV plus a random walk of 10 µV/√s, seed 15.
fn record(n: usize) -> Vec<f64> {
    let mut rng = SmallRng::seed_from_u64(15);
    let mut walk = 0.0;
    let step = 1e-5 / RATE_HZ.sqrt();
    (0..n)
        .map(|_| {
            walk += step * rng.sample::<f64, _>(StandardNormal);
            walk + 1e-3 * rng.sample::<f64, _>(StandardNormal)
        })
        .collect()
}

/// Writes the CSVs and the `.npy` of `y` into `dir` (unless they are there already).
fn write_inputs(dir: &Path, y: &[f64]) -> anyhow::Result<()> {
    use std::io::Write;
    let done = dir.join("complete");
    if done.exists() {
        return Ok(());
    }
    std::fs::create_dir_all(dir)?;
    let mut one = std::io::BufWriter::new(std::fs::File::create(dir.join("one.csv"))?);
    writeln!(one, "ax")?;
    for v in y {
        writeln!(one, "{v}")?;
    }
    one.flush()?;
    // The other six columns: independent white noise (seed 16), gz is the fourth.
    let mut rng = SmallRng::seed_from_u64(16);
    let mut seven = std::io::BufWriter::new(std::fs::File::create(dir.join("seven.csv"))?);
    writeln!(seven, "ax,ay,az,gz,gx,gy,t")?;
    for v in y {
        let mut other = || 1e-3 * rng.sample::<f64, _>(StandardNormal);
        let (a, b, c) = (other(), other(), other());
        let (d, e, f) = (other(), other(), other());
        writeln!(seven, "{a},{b},{c},{v},{d},{e},{f}")?;
    }
    seven.flush()?;
    // NumPy format 1.0: magic, header length, a dict padded to 64 bytes, then the values.
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({},), }}",
        y.len()
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut npy = std::io::BufWriter::new(std::fs::File::create(dir.join("y.npy"))?);
    npy.write_all(b"\x93NUMPY\x01\x00")?;
    npy.write_all(&(header.len() as u16).to_le_bytes())?;
    npy.write_all(header.as_bytes())?;
    for v in y {
        npy.write_all(&v.to_le_bytes())?;
    }
    npy.flush()?;
    std::fs::write(done, "")?;
    Ok(())
}

/// Python (a): load + oadev; (b): oadev alone, timed inside. Both print one JSON line.
const PEER: &str = r#"
import json, resource, sys, time
import numpy as np, allantools
mode, path, rate = sys.argv[1], sys.argv[2], float(sys.argv[3])
if mode == "load":
    col = int(sys.argv[4])
    y = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(col,))
else:
    y = np.load(path)
t0 = time.perf_counter()
taus, ad, ade, ns = allantools.oadev(y, rate=rate, data_type="freq", taus="octave")
t1 = time.perf_counter()
print(json.dumps({"oadev_s": t1 - t0, "taus": list(map(float, taus)),
                  "devs": list(map(float, ad)), "ns": list(map(int, ns)),
                  "maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"#;

/// One strapcal run: wall seconds, its timings line's fields, the Allan points (τ, σ).
struct StrapcalRun {
    wall_s: f64,
    phases: Vec<(String, f64)>,
    points: Vec<(f64, f64)>,
}

fn strapcal(exe: &Path, input: &Path, column: Option<&str>) -> anyhow::Result<StrapcalRun> {
    let mut cmd = Command::new(exe);
    cmd.args(["allan", "--input"])
        .arg(input)
        .args(["--rate", &RATE_HZ.to_string(), "--format", "json"])
        .env("STRAPCAL_TIMINGS", "1");
    if let Some(c) = column {
        cmd.args(["--column", c]);
    }
    let start = Instant::now();
    let out = cmd.output()?;
    let wall_s = start.elapsed().as_secs_f64();
    anyhow::ensure!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix("strapcal allan timings: "))
        .ok_or_else(|| anyhow::anyhow!("no timings line in {stderr}"))?;
    let phases = line
        .split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .filter_map(|(k, v)| Some((k.to_owned(), v.parse().ok()?)))
        .collect();
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let column = json
        .get(0)
        .ok_or_else(|| anyhow::anyhow!("no column in the output"))?;
    let points = column["allan"]["points"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            (
                p["tau_s"].as_f64().unwrap_or(f64::NAN),
                p["dev"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect();
    Ok(StrapcalRun {
        wall_s,
        phases,
        points,
    })
}

/// One Python run: wall seconds, oadev's own seconds, peak RSS (KiB), (τ, σ) points.
struct PeerRun {
    wall_s: f64,
    oadev_s: f64,
    maxrss_kib: f64,
    points: Vec<(f64, f64)>,
}

fn peer(python: &Path, script: &Path, args: &[&str]) -> anyhow::Result<PeerRun> {
    let mut cmd = Command::new(python);
    cmd.arg(script).args(args);
    let start = Instant::now();
    let out = cmd.output()?;
    let wall_s = start.elapsed().as_secs_f64();
    anyhow::ensure!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let list = |key: &str| -> Vec<f64> {
        json[key]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(serde_json::Value::as_f64)
            .collect()
    };
    Ok(PeerRun {
        wall_s,
        oadev_s: json["oadev_s"].as_f64().unwrap_or(f64::NAN),
        maxrss_kib: json["maxrss_kib"].as_f64().unwrap_or(f64::NAN),
        points: list("taus").into_iter().zip(list("devs")).collect(),
    })
}

/// Worst relative difference of the deviations, after checking the grids agree.
fn compare(what: &str, ours: &[(f64, f64)], theirs: &[(f64, f64)]) -> anyhow::Result<f64> {
    anyhow::ensure!(
        ours.len() == theirs.len(),
        "{what}: strapcal has {} τ, allantools {}",
        ours.len(),
        theirs.len()
    );
    let mut worst = 0.0f64;
    for (&(tau, dev), &(their_tau, their_dev)) in ours.iter().zip(theirs) {
        anyhow::ensure!(
            ((tau - their_tau) / tau).abs() < 1e-12,
            "{what}: τ {tau} against {their_tau}"
        );
        let rel = ((dev - their_dev) / their_dev).abs();
        anyhow::ensure!(
            rel <= 1e-9,
            "{what}: at τ = {tau} s strapcal {dev:e}, allantools {their_dev:e} ({rel:.1e})"
        );
        worst = worst.max(rel);
    }
    Ok(worst)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median wall seconds of `repeats` runs of `cmd` (stdout to /dev/null).
fn floor_s(repeats: usize, program: &str, args: &[&Path]) -> anyhow::Result<f64> {
    let mut times = Vec::new();
    for _ in 0..repeats {
        let start = Instant::now();
        let status = Command::new(program)
            .args(args)
            .stdout(Stdio::null())
            .status()?;
        anyhow::ensure!(status.success(), "{program} failed");
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// Memory bandwidth: GB/s summing a 400 MB array on one thread and on all (median of 5).
fn bandwidth() -> (f64, f64) {
    let data = vec![1.0f64; 50_000_000];
    let bytes = (data.len() * 8) as f64;
    let sum = |chunk: &[f64]| -> f64 {
        let (c, r) = chunk.as_chunks::<8>();
        let mut acc = [0.0; 8];
        for x in c {
            for (a, v) in acc.iter_mut().zip(x) {
                *a += v;
            }
        }
        acc.iter().sum::<f64>() + r.iter().sum::<f64>()
    };
    let time = |f: &dyn Fn() -> f64| {
        median(
            (0..5)
                .map(|_| {
                    let start = Instant::now();
                    std::hint::black_box(f());
                    start.elapsed().as_secs_f64()
                })
                .collect(),
        )
    };
    let one = time(&|| sum(&data));
    let all = time(&|| data.par_chunks(1 << 20).map(sum).sum());
    (bytes / one / 1e9, bytes / all / 1e9)
}

/// The interop venv's python, created like the interop tests do if it lacks allantools.
fn python() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("STRAPCAL_INTEROP_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let venv = root().join("target/interop-venv");
    let python = venv.join("bin/python");
    let ready = || {
        Command::new(&python)
            .args(["-c", "import numpy, allantools"])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if !ready() {
        let lock = std::fs::File::create(root().join("target/interop-venv.lock"))?;
        lock.lock()?;
        if !ready() {
            Command::new("python3")
                .args(["-m", "venv"])
                .arg(&venv)
                .status()?;
            Command::new(venv.join("bin/pip"))
                .args(["install", "-q", "-r"])
                .arg(root().join("tests/interop/requirements.txt"))
                .status()?;
        }
    }
    Ok(python)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let samples: usize = flag(&args, "--samples").map_or(Ok(10_000_000), str::parse)?;
    let repeats: usize = flag(&args, "--repeats").map_or(Ok(5), str::parse)?;
    let seven_peer = args.iter().any(|a| a == "--seven-peer");

    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--release", "--bin", "strapcal"])
        .current_dir(root())
        .status()?;
    anyhow::ensure!(status.success(), "cargo build --release failed");
    let exe = root().join("target/release/strapcal");
    let python = python()?;
    let dir = root().join(format!("target/bench-allan/n{samples}"));
    let y = record(samples);
    write_inputs(&dir, &y)?;
    drop(y);
    let script = dir.join("peer.py");
    std::fs::write(&script, PEER)?;
    let (one, seven, npy) = (
        dir.join("one.csv"),
        dir.join("seven.csv"),
        dir.join("y.npy"),
    );
    let size = |p: &Path| std::fs::metadata(p).map_or(0.0, |m| m.len() as f64 / 1e6);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "allan vs allantools: {samples} samples at {RATE_HZ} Hz, octave τ; one.csv {:.0} MB, \
         seven.csv {:.0} MB; {} threads; load average {}",
        size(&one),
        size(&seven),
        rayon::current_num_threads(),
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );

    let rate = RATE_HZ.to_string();
    let (one_s, seven_s, npy_s) = (
        one.to_string_lossy().into_owned(),
        seven.to_string_lossy().into_owned(),
        npy.to_string_lossy().into_owned(),
    );
    let mut ours = Vec::new();
    let mut ours7 = Vec::new();
    let mut whole = Vec::new();
    let mut in_memory = Vec::new();
    let mut whole7 = Vec::new();
    let mut worst = 0.0f64;
    for _ in 0..repeats {
        let run = strapcal(&exe, &one, None)?;
        let a = peer(&python, &script, &["load", &one_s, &rate, "0"])?;
        let run7 = strapcal(&exe, &seven, Some("gz"))?;
        let b = peer(&python, &script, &["memory", &npy_s, &rate])?;
        worst = worst
            .max(compare(
                "one.csv vs np.loadtxt + oadev",
                &run.points,
                &a.points,
            )?)
            .max(compare(
                "seven.csv --column gz vs oadev",
                &run7.points,
                &b.points,
            )?);
        if seven_peer {
            let a7 = peer(&python, &script, &["load", &seven_s, &rate, "3"])?;
            worst = worst.max(compare("seven.csv vs loadtxt", &run7.points, &a7.points)?);
            whole7.push(a7);
        }
        ours.push(run);
        ours7.push(run7);
        whole.push(a);
        in_memory.push(b);
    }
    report(&ours, &ours7, &whole, &in_memory, &whole7, samples)?;
    println!(
        "  deviations: allantools = strapcal at all {} τ, worst relative difference {worst:.1e} \
         (limit 1e-9)",
        ours[0].points.len()
    );
    let cat = floor_s(repeats, "cat", &[&one])?;
    let wc = floor_s(repeats, "wc", &[Path::new("-l"), &one])?;
    let cat7 = floor_s(repeats, "cat", &[&seven])?;
    println!(
        "  read-once floor: cat one.csv > /dev/null {:.3} s, wc -l one.csv {:.3} s, \
         cat seven.csv {:.3} s",
        cat, wc, cat7
    );
    let (bw1, bw_all) = bandwidth();
    let sums_gb = samples as f64 * 8.0 / 1e9;
    let grid = median(ours.iter().map(|r| phase(r, "grid")).collect());
    println!(
        "  memory bandwidth (sum of 400 MB): {bw1:.1} GB/s one thread, {bw_all:.1} GB/s all; \
         the sums ({:.0} MB) read once: {:.3} s; grid {grid:.3} s = {:.1} such reads",
        sums_gb * 1e3,
        sums_gb / bw_all,
        grid / (sums_gb / bw_all)
    );
    Ok(())
}

/// One field of a run's timings line (NaN if absent).
fn phase(run: &StrapcalRun, key: &str) -> f64 {
    run.phases
        .iter()
        .find(|(k, _)| k == key)
        .map_or(f64::NAN, |(_, v)| *v)
}

fn report(
    ours: &[StrapcalRun],
    ours7: &[StrapcalRun],
    whole: &[PeerRun],
    in_memory: &[PeerRun],
    whole7: &[PeerRun],
    samples: usize,
) -> anyhow::Result<()> {
    let m = |f: &dyn Fn(usize) -> f64, n: usize| median((0..n).map(f).collect());
    let n = ours.len();
    let t_ours = m(&|i| ours[i].wall_s, n);
    let t_ours7 = m(&|i| ours7[i].wall_s, n);
    let t_whole = m(&|i| whole[i].wall_s, n);
    let t_mem = m(&|i| in_memory[i].oadev_s, n);
    let rss = |runs: &[StrapcalRun]| m(&|i| phase(&runs[i], "peak_rss_kib"), runs.len()) / 1024.0;
    println!("  medians of {n} alternating runs          wall s    peak RSS MiB   B/sample");
    let row = |name: &str, t: f64, mib: f64| {
        println!(
            "  {name:<40} {t:>7.3}   {mib:>10.1}   {:>8.2}",
            mib * 1048576.0 / samples as f64
        );
    };
    row("strapcal allan one.csv (whole command)", t_ours, rss(ours));
    row("strapcal allan seven.csv --column gz", t_ours7, rss(ours7));
    row(
        "python np.loadtxt + oadev (whole script)",
        t_whole,
        m(&|i| whole[i].maxrss_kib, n) / 1024.0,
    );
    if !whole7.is_empty() {
        row(
            "python loadtxt(usecols=3) + oadev, seven",
            m(&|i| whole7[i].wall_s, whole7.len()),
            m(&|i| whole7[i].maxrss_kib, whole7.len()) / 1024.0,
        );
    }
    row(
        "allantools.oadev alone, in memory",
        t_mem,
        m(&|i| in_memory[i].maxrss_kib, n) / 1024.0,
    );
    println!(
        "  ratios: oadev in memory / strapcal {:.2}× (target ≥ 20), loadtxt + oadev / strapcal \
         {:.2}× (target ≥ 10); seven.csv --column / one.csv {:.2}×",
        t_mem / t_ours,
        t_whole / t_ours,
        t_ours7 / t_ours
    );
    for (name, runs) in [("one.csv", ours), ("seven.csv --column gz", ours7)] {
        let fields = ["parse", "append", "grid", "fit", "output", "total"];
        let parts: Vec<String> = fields
            .iter()
            .map(|f| format!("{f} {:.3}", m(&|i| phase(&runs[i], f), runs.len())))
            .collect();
        println!(
            "  strapcal {name} phases (s, medians): {}; read by {} thread(s)",
            parts.join(", "),
            phase(&runs[0], "threads")
        );
    }
    Ok(())
}
