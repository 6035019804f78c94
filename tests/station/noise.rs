//! Noise characterization on the simulated block (its noise types, the `noise` procedure,
//! storage, HTTP plot, export) and the Allan pilot of the channel procedure. Seeds are fixed
//! and named in failure messages.

use std::path::Path;
use std::process::{Command, Output};

use strapcal::config::Config;
use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::Request;
use strapcal_drivers::{InputSource, SerialNumber};
use strapcal_procedures::allan::analyze;

pub(crate) fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

pub(crate) fn run(args: &[&str], input: &Path) -> Output {
    strapcal()
        .args(["allan", "--input"])
        .arg(input)
        .args(args)
        .output()
        .unwrap()
}

/// Zero-input volts of channel 0 of a simulated block whose channel 0 has `edit` applied.
fn simulated_zero(edit: impl Fn(&mut BlockSpec), samples: usize, rate_hz: u32) -> Vec<f64> {
    let mut spec = BlockSpec::random(21, SerialNumber::parse("SIM-NOISE").unwrap());
    edit(&mut spec);
    let lsb_v = spec.adc.full_scale_v / f64::from(1u32 << (spec.adc.bits - 1));
    let mut device = SimDevice::new(spec);
    let _ = device.handle(Request::Configure {
        sample_rate_hz: rate_hz,
        channel_mask: 1,
    });
    let _ = device.handle(Request::SetInput {
        channel_mask: 1,
        input: InputSource::Zero,
    });
    let _ = device.handle(Request::StartStream);
    (0..samples)
        .map(|_| f64::from(device.next_sample().expect("streaming").codes[0]) * lsb_v)
        .collect()
}

#[test]
fn simulated_bias_instability_shows_a_flicker_floor() {
    // B = 20 µV, white 1 µV per sample at 100 Hz: the floor 0.664·B = 13 µV dominates from
    // τ ≈ 1 s to the longest correlation time (1000 s).
    let b_v = 20e-6;
    let y = simulated_zero(
        |s| {
            s.channels[0].noise_v = 1e-6;
            s.channels[0].bias_instability_v = b_v;
        },
        1 << 18,
        100,
    );
    let noise = analyze(y, 100.0, "V", 0.95, 0).unwrap();
    let floor: Vec<f64> = noise
        .allan
        .points
        .iter()
        .filter(|p| (2.0..=200.0).contains(&p.tau_s))
        .map(|p| p.dev / 0.664)
        .collect();
    assert!(floor.len() >= 5);
    for b in &floor {
        assert!(
            (b / b_v - 1.0).abs() < 0.5,
            "block seed 21: B read {b:e} vs {b_v:e}: {floor:?}"
        );
    }
    let terms = noise.terms.unwrap();
    let fitted = terms.bias_instability.expect("B visible");
    assert_eq!(fitted.unit, "V");
    assert!(
        (fitted.value / b_v - 1.0).abs() < 0.4,
        "block seed 21: {fitted:?}"
    );
}

/// IEEE 952's flicker floor σ_A = 0.664·B, measured on the simulated block over 12 noise
/// seeds: at every octave τ from 1 to 32 s the mean of σ_A/(0.664·B) lies within 10 % of 1
/// (the decade sum of Gauss–Markov processes ripples by a few % about the floor; 12 records of
/// 2621 s leave about 3 % of scatter in the mean at 32 s).
#[test]
fn simulated_bias_instability_floor_is_0_664_b_over_seeds() {
    let b_v = 20e-6;
    let seeds = 12u64;
    let mut sums: Vec<(f64, f64)> = Vec::new();
    for seed in 0..seeds {
        let y = simulated_zero(
            |s| {
                s.noise_seed = 5000 + seed;
                s.channels[0].noise_v = 1e-7;
                s.channels[0].bias_instability_v = b_v;
            },
            1 << 18,
            100,
        );
        let noise = analyze(y, 100.0, "V", 0.95, 0).unwrap();
        let floor = noise
            .allan
            .points
            .iter()
            .filter(|p| (1.0..=32.0).contains(&p.tau_s));
        for (k, p) in floor.enumerate() {
            if sums.len() <= k {
                sums.push((p.tau_s, 0.0));
            }
            sums[k].1 += p.dev / (0.664 * b_v) / seeds as f64;
        }
    }
    assert!(sums.len() >= 5, "{sums:?}");
    println!("σ_A/(0.664·B) over {seeds} seeds, by τ: {sums:.3?}");
    for (tau_s, ratio) in &sums {
        assert!(
            (ratio - 1.0).abs() < 0.1,
            "at τ = {tau_s} s: {ratio:.3} ({sums:.3?})"
        );
    }
}

/// The configuration issue 15 reported on (white 2 µV per sample and B = 5 µV, 100 Hz): the
/// old fit missed the curve at 14 of 15 τ and still called B = 1.54 µV ± 13 nV and a K that
/// is not there significant. Over 8 noise seeds of 2¹⁸ samples the fit now either fits (on
/// the whole curve or a trimmed range it names) with B within 3u plus the Gauss–Markov
/// sum's 5 % ripple of the truth and no significant K, or says it does not fit and calls
/// nothing significant. (The B = 1.54 µV figure is the issue's, not re-measured here.)
#[test]
fn the_simulated_bias_instability_is_fitted_or_refused_never_misreported() {
    let b_v = 5e-6;
    let (mut fitted, mut refused) = (0, 0);
    for seed in 0..8u64 {
        let y = simulated_zero(
            |s| {
                s.noise_seed = 7000 + seed;
                s.channels[0].noise_v = 2e-6;
                s.channels[0].bias_instability_v = b_v;
            },
            1 << 18,
            100,
        );
        let terms = analyze(y, 100.0, "V", 0.95, 0).unwrap().terms.unwrap();
        let fit = terms.fit.as_ref().unwrap();
        let significant = terms
            .named()
            .iter()
            .filter(|(_, t)| t.is_some_and(|t| t.significant))
            .count();
        if !fit.fits {
            refused += 1;
            assert_eq!(significant, 0, "seed {seed}: {terms:?}");
            assert!(!fit.failing.is_empty(), "seed {seed}: {fit:?}");
            continue;
        }
        fitted += 1;
        let b = terms.bias_instability.as_ref().expect("B fitted");
        assert!(
            (b.value - b_v).abs() <= 3.0 * b.u + 0.05 * b_v,
            "seed {seed}: B {b:?} vs {b_v:e}, fit over {:?}",
            fit.range
        );
        assert!(
            terms
                .rate_random_walk
                .as_ref()
                .is_none_or(|k| !k.significant),
            "seed {seed}: {terms:?}"
        );
        println!(
            "seed {seed}: B = {:.3e} ± {:.1e} V over {:.2}–{:.1} s (whole curve fits: {})",
            b.value,
            b.u,
            fit.range.from_s,
            fit.range.to_s,
            fit.whole_curve.is_none()
        );
    }
    println!("issue 15's configuration: fitted {fitted}, refused {refused} of 8");
    // Measured: 4 fitted (after trimming the τ below the sum's shortest correlation time,
    // 0.1 s, where the curve is not flicker), 4 refused.
    assert!(fitted >= 3, "fitted only {fitted} of 8");
}

#[test]
fn simulated_ramp_and_ripple_are_visible() {
    let y = simulated_zero(
        |s| {
            s.channels[0].noise_v = 5e-6;
            s.channels[0].ramp_v_per_s = 1e-6;
        },
        1 << 17,
        100,
    );
    let terms = analyze(y, 100.0, "V", 0.95, 0).unwrap().terms.unwrap();
    let r = terms.rate_ramp.expect("ramp visible");
    assert!((r.value / 1e-6 - 1.0).abs() < 0.1, "block seed 21: {r:?}");
    // A channel ripple of 10 µV at 7 Hz raises σ_A at τ ≈ half its period above the white
    // level, and averages out over whole periods.
    let plain = simulated_zero(|s| s.channels[0].noise_v = 1e-6, 1 << 14, 100);
    let rippled = simulated_zero(
        |s| {
            s.channels[0].noise_v = 1e-6;
            s.channels[0].ripple_amplitude_v = 10e-6;
            s.channels[0].ripple_hz = 7.0;
        },
        1 << 14,
        100,
    );
    let a = analyze(plain, 100.0, "V", 0.95, 0).unwrap();
    let b = analyze(rippled, 100.0, "V", 0.95, 0).unwrap();
    let at = |n: &strapcal_procedures::allan::ChannelNoise, m: usize| {
        n.allan.points.iter().find(|p| p.m == m).unwrap().dev
    };
    assert!(
        at(&b, 8) > 3.0 * at(&a, 8),
        "{} vs {}",
        at(&b, 8),
        at(&a, 8)
    );
}

/// A noise run of 20 s at 1000 Hz on block seed 31 (channel `ax` with a random walk of
/// 20 µV/√s, which the fit's honest u tells from flicker on a record this short), stored in a
/// file database.
async fn noise_run() -> (tempfile::TempDir, Store, i64, BlockSpec) {
    let (dir, store) = crate::support::file_store().await;
    let mut spec = crate::support::block(31);
    spec.channels[0].drift_v_per_sqrt_s = 2e-5;
    let mut station = crate::support::quick_config().station;
    station.noise.duration_s = 20.0;
    let config = Config::from_station(station).unwrap();
    let mut opened = crate::support::open(spec.clone(), MockTransport::Direct, &config).await;
    let run = RunContext {
        procedure: Procedure::Noise,
        ..RunContext::default()
    };
    let report = calibrate(opened.board.as_mut(), &config, &store, &run, &NoProgress)
        .await
        .unwrap();
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    (dir, store, report.run_id.unwrap(), spec)
}

#[tokio::test]
async fn noise_run_is_stored_with_curves_terms_and_recording() {
    let (_dir, store, run_id, spec) = noise_run().await;
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.procedure, "noise");
    assert!(
        store
            .current_coefficients(&spec.serial)
            .await
            .unwrap()
            .is_none(),
        "a noise run makes no coefficient set"
    );
    let channels = store.noise(run_id).await.unwrap();
    assert_eq!(channels.len(), 8);
    for c in &channels {
        assert_eq!(c.samples, 20_000);
        // m = 1 … 8192 (2·8192 ≤ 20 000): 14 points.
        assert_eq!(c.allan.len(), 14, "{}", c.channel);
        assert_eq!(c.allan[0].n_terms, 19_999);
        assert!(
            c.allan
                .iter()
                .all(|p| p.ci_low <= p.dev && p.dev <= p.ci_high)
        );
    }
    // White density N = noise_v/√rate on a channel without drift (block seed 31).
    let ay = &channels[1];
    let n = ay.terms.iter().find(|t| t.term == "N").expect("N of ay");
    let truth = spec.channels[1].noise_v / 1000f64.sqrt();
    assert_eq!(n.unit, "V/√Hz");
    assert!(
        (n.value - truth).abs() < 4.0 * n.u,
        "ay: {n:?} vs {truth:e}"
    );
    // The random walk on ax shows as K.
    let ax = &channels[0];
    let k = ax.terms.iter().find(|t| t.term == "K").expect("K of ax");
    assert!((k.value / 2e-5 - 1.0).abs() < 0.5, "ax: {k:?} vs 2e-5");
    assert!(k.significant, "ax: {k:?}");
    let fit = ax.fit_check.as_ref().expect("the fit is checked");
    assert!(fit.fits, "ax: {fit:?}");
    let recording = store.noise_recording(run_id).await.unwrap().unwrap();
    assert_eq!(recording.channels[0], "ax");
    assert_eq!(recording.volts[0].len(), 20_000);
}

#[tokio::test]
async fn allan_plot_is_served_as_svg_over_http() {
    let (_dir, store, run_id, _) = noise_run().await;
    let server = crate::http::Server::start(store).await;
    let (status, svg) = server.get(&format!("/runs/{run_id}/allan/ax.svg")).await;
    assert_eq!(status, 200, "{svg}");
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for part in [
        "class=\"ci-band\"",
        "class=\"adev\"",
        "class=\"hdev\"",
        "slope-N",
        "slope-K",
        "V/√Hz",
    ] {
        assert!(svg.contains(part), "missing {part}: {svg}");
    }
    assert_eq!(svg.matches("<circle").count(), 14);
    let (status, json) = server.get_json(&format!("/api/runs/{run_id}/noise")).await;
    assert_eq!(status, 200);
    assert_eq!(json.as_array().unwrap().len(), 8);
    assert_eq!(json[0]["channel"], "ax");
    assert_eq!(json[0]["allan"].as_array().unwrap().len(), 14);
    // Each point names the noise type its Greenhall EDF assumed; each channel its fit check.
    assert!(
        json[0]["allan"]
            .as_array()
            .unwrap()
            .iter()
            .all(|p| p["noise_alpha"].is_i64())
    );
    assert_eq!(
        json[0]["fit_check"]["fits"], true,
        "{}",
        json[0]["fit_check"]
    );
    assert!(json[0]["fit_check"]["p_value"].as_f64().unwrap() >= 0.01);
    let (status, page) = server.get(&format!("/runs/{run_id}/noise")).await;
    assert_eq!(status, 200);
    assert!(page.contains(&format!("/runs/{run_id}/allan/gz.svg")));
    assert!(
        page.contains("class=\"fit-check fits\">IEEE 952 model over 0.001–8.192 s: fits"),
        "{page}"
    );
    let (status, _) = server.get(&format!("/runs/{run_id}/allan/nope.svg")).await;
    assert_eq!(status, 404);
    let (status, _) = server.get(&format!("/runs/{run_id}/allan/ax.png")).await;
    assert_eq!(status, 404);
    let (status, _) = server.get("/runs/abc/allan/ax.svg").await;
    assert_eq!(status, 400);
}

/// The stored curves (exact integer sums of the codes) and `strapcal allan`'s (f64 sums of
/// the exported volts) as CSV: the same rows, the deviations and intervals to 2e-12
/// relative (the f64 sums' rounding), each term within 1e-8 of its uncertainty.
fn same_curve_csv(stored: &str, reanalysed: &str) {
    let (a, b): (Vec<&str>, Vec<&str>) = (stored.lines().collect(), reanalysed.lines().collect());
    assert_eq!(a.len(), b.len(), "{stored}\nvs\n{reanalysed}");
    for (x, y) in a.iter().zip(&b) {
        let (x, y): (Vec<&str>, Vec<&str>) = (x.split(',').collect(), y.split(',').collect());
        assert_eq!(x.len(), y.len(), "{x:?} vs {y:?}");
        let num = |s: &str| s.parse::<f64>().ok();
        if x.len() == 6 && num(x[2]).is_some() && num(x[1]).is_some() {
            // column,tau_s,adev,ci_low,ci_high,n_terms
            assert_eq!((x[0], x[1], x[5]), (y[0], y[1], y[5]));
            for k in 2..5 {
                let (p, q) = (num(x[k]).unwrap(), num(y[k]).unwrap());
                assert!(((p - q) / q).abs() < 2e-12, "{x:?} vs {y:?}");
            }
        } else if x.len() == 6 && num(x[2]).is_some() {
            // column,term,value,u,unit,significant
            assert_eq!((x[0], x[1], x[4], x[5]), (y[0], y[1], y[4], y[5]));
            let (v, w) = (num(x[2]).unwrap(), num(y[2]).unwrap());
            let (u, uu) = (num(x[3]).unwrap(), num(y[3]).unwrap());
            assert!(
                (v - w).abs() < 1e-8 * uu && (u - uu).abs() < 1e-8 * uu,
                "{x:?} vs {y:?}"
            );
        } else {
            assert_eq!(x, y);
        }
    }
}

#[tokio::test]
async fn exported_recording_reanalyses_to_the_stored_curve() {
    let (dir, store, run_id, _) = noise_run().await;
    let stored = store.noise(run_id).await.unwrap();
    store.close().await;
    let db = dir.path().join("strapcal.db");
    let csv = dir.path().join("samples.csv");
    let out = strapcal()
        .args(["export", &run_id.to_string(), "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().next().unwrap(), "ax,ay,az,gx,gy,gz,t1,t2");
    // The stored curve exports in the format `strapcal allan` prints.
    let curve = dir.path().join("curve.csv");
    let out = strapcal()
        .args(["export", &run_id.to_string(), "--curve"])
        .arg(&curve)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let curve_text = std::fs::read_to_string(&curve).unwrap();
    let allan = run(&["--rate", "1000"], &csv);
    same_curve_csv(&curve_text, &String::from_utf8_lossy(&allan.stdout));
    assert_eq!(text.lines().count(), 20_001);
    let out = run(
        &["--rate", "1000", "--column", "ay", "--format", "json"],
        &csv,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let points = json[0]["allan"]["points"].as_array().unwrap();
    assert_eq!(points.len(), stored[1].allan.len());
    for (p, s) in points.iter().zip(&stored[1].allan) {
        let dev = p["dev"].as_f64().unwrap();
        assert!(((dev - s.dev) / s.dev).abs() < 1e-12, "{dev} vs {}", s.dev);
    }
    let out = strapcal()
        .args(["export", "999", "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("run 999"));
}

#[test]
fn calibrate_procedure_noise_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let config = dir.path().join("station.toml");
    std::fs::write(&config, "[noise]\nduration_s = 5.0\n").unwrap();
    let out = strapcal()
        .args(["calibrate", "--mock", "--serial", "SB-NOISE-1", "--quiet"])
        .args(["--procedure", "noise", "--config"])
        .arg(&config)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("PASSED") && stdout.contains("N = "),
        "{stdout}"
    );
    let out = strapcal()
        .args(["history", "SB-NOISE-1", "--format", "json", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let runs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(runs[0]["procedure"], "noise");
    let csv = dir.path().join("rec.csv");
    let id = runs[0]["id"].as_i64().unwrap().to_string();
    let out = strapcal()
        .args(["export", &id, "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        5_001
    );
}

/// Runs the channel calibration of block seed 41 with a random walk on every channel and
/// returns the plan event's message.
async fn plan_message(allan_pilot_s: f64) -> String {
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = crate::support::block(41);
    for ch in &mut spec.channels {
        ch.drift_v_per_sqrt_s = 1e-6;
    }
    let mut station = crate::support::quick_config().station;
    station.channels.allan_pilot_s = allan_pilot_s;
    station.channels.samples_per_cycle = 2000;
    station.channels.max_cycles = 400;
    let config = Config::from_station(station).unwrap();
    let mut opened = crate::support::open(spec, MockTransport::Direct, &config).await;
    let report = calibrate(
        opened.board.as_mut(),
        &config,
        &store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .unwrap();
    report
        .log
        .events
        .iter()
        .find(|e| e.kind == "plan")
        .map(|e| e.message.clone())
        .unwrap_or_else(|| panic!("no plan event (block seed 41): {:?}", report.reason))
}

fn numbers_after<'a>(message: &'a str, key: &str) -> &'a str {
    message
        .split(key)
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("{key:?} not in {message:?}"))
}

#[tokio::test]
async fn allan_pilot_cuts_the_cycle_and_predicts_the_drift() {
    let white = plan_message(0.0).await;
    let allan = plan_message(60.0).await;
    eprintln!("white plan: {white}\nAllan plan: {allan}");
    assert!(
        !white.contains("Allan") && allan.contains("from the Allan pilot"),
        "{allan}"
    );
    let m_white: usize = numbers_after(&white, "cycles of ").parse().unwrap();
    let m_allan: usize = numbers_after(&allan, "cycles of ").parse().unwrap();
    assert_eq!(m_white, 2000);
    assert!(m_allan < m_white, "M {m_allan} vs {m_white}: {allan}");
    let u = |m: &str| -> f64 { numbers_after(m, "up to ").parse().unwrap() };
    assert!(
        u(&allan) > u(&white),
        "the Allan prediction includes the drift: {allan} / {white}"
    );
}

#[tokio::test]
async fn a_saturated_channel_fails_the_noise_run_and_stores_no_analysis() {
    // The recording is kept, marked partial (the run failed), and never analysed.
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = crate::support::block(32);
    spec.faults.saturate_channel = Some("az".into());
    let mut station = crate::support::quick_config().station;
    station.noise.duration_s = 2.0;
    let config = Config::from_station(station).unwrap();
    let mut opened = crate::support::open(spec, MockTransport::Direct, &config).await;
    let run = RunContext {
        procedure: Procedure::Noise,
        ..RunContext::default()
    };
    let report = calibrate(opened.board.as_mut(), &config, &store, &run, &NoProgress)
        .await
        .unwrap();
    assert_eq!(report.status, RunStatus::Failed);
    let reason = report.reason.unwrap();
    assert!(reason.contains("az"), "block seed 32: {reason}");
    let run_id = report.run_id.unwrap();
    assert!(store.noise(run_id).await.unwrap().is_empty());
    let recording = store.noise_recording(run_id).await.unwrap().unwrap();
    assert!(!recording.complete);
    assert_eq!(recording.volts[0].len(), 2_000);
}
