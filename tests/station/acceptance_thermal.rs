//! Procedure `acceptance` at chamber temperatures (`acceptance.temperatures_c`): a block
//! whose sensors drift with temperature is not accepted at a temperature its model does not
//! compensate, naming the point and the temperature; once a thermal calibration has written
//! the thermal model into the block, the same block is accepted there.

use strapcal::config::Config;
use strapcal::station::{Fixtures, NoProgress, Procedure, RunContext, RunReport, calibrate_with};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::chamber::{Chamber, SimChamber};
use strapcal_drivers::mock::SimBoard;
use strapcal_drivers::rig::{Rig, SimRig};

use crate::thermal::{thermal_bench, thermal_block, thermal_config};

/// Temperatures between the thermal calibration's setpoints (−40 … 60 °C).
const TEMPERATURES_C: [f64; 2] = [32.0, 50.0];

/// The thermal test settings, with the acceptance at `TEMPERATURES_C`.
fn config() -> Config {
    let mut station = thermal_config().station;
    station.acceptance.temperatures_c = TEMPERATURES_C.to_vec();
    Config::from_station(station).expect("valid configuration")
}

/// One block in its simulated chamber on its simulated rig, kept across runs.
struct Bench {
    board: SimBoard,
    rig: SimRig,
    chamber: SimChamber,
}

impl Bench {
    /// Block `seed` powered up at its steady temperature in still air (core = air +
    /// self-heating), so the sensor calibration sees a constant temperature.
    fn new(seed: u64, config: &Config) -> Self {
        let mut spec = thermal_block(seed);
        let thermal = spec.thermal.as_mut().expect("a thermal block");
        thermal.initial_c = Some(spec.environment.temperature_c + thermal.self_heating_c);
        let (board, rig, chamber, _) = thermal_bench(&spec, config);
        Self {
            board,
            rig,
            chamber,
        }
    }

    async fn run(&mut self, procedure: Procedure, config: &Config, store: &Store) -> RunReport {
        calibrate_with(
            &mut self.board,
            Fixtures {
                rig: Some(&mut self.rig as &mut dyn Rig),
                chamber: Some(&mut self.chamber as &mut dyn Chamber),
            },
            config,
            store,
            &RunContext {
                procedure,
                ..RunContext::default()
            },
            &NoProgress,
        )
        .await
        .expect("the station itself works")
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn acceptance_at_chamber_temperatures_needs_the_thermal_model_in_the_block() {
    let config = config();
    let store = Store::open_in_memory().await.unwrap();
    // A block whose scale at room temperature passes the sensor calibration's datasheet
    // check (many seeded thermal blocks do not: their coefficients move it beyond).
    let mut bench = Bench::new(61_002, &config);
    let full = bench.run(Procedure::Full, &config, &store).await;
    assert_eq!(full.status, RunStatus::Passed, "{:?}", full.reason);

    // The reference-temperature model only: the points at the chamber temperatures fail.
    let before = bench.run(Procedure::Acceptance, &config, &store).await;
    assert_eq!(before.status, RunStatus::Failed, "{:?}", before.reason);
    let reason = before.reason.clone().unwrap_or_default();
    assert!(reason.contains("°C"), "{reason}");
    let detail = store
        .run_detail(before.run_id.unwrap())
        .await
        .unwrap()
        .unwrap();
    let steps = |t: f64| {
        detail
            .measurements
            .iter()
            .filter(|m| {
                m.step.starts_with("acceptance: ") && m.step.ends_with(&format!(" at {t} °C"))
            })
            .count()
    };
    // Every point again at each temperature: 6 positions and 12 rates, 6 residuals each.
    for t in TEMPERATURES_C {
        assert_eq!(steps(t), (6 + 12) * 6, "points at {t} °C");
    }

    // The thermal calibration writes the thermal model into the block: accepted everywhere.
    let thermal = bench.run(Procedure::Thermal, &config, &store).await;
    assert_eq!(thermal.status, RunStatus::Passed, "{:?}", thermal.reason);
    assert!(thermal.model_write.as_ref().is_some_and(|w| w.active));
    let after = bench.run(Procedure::Acceptance, &config, &store).await;
    assert_eq!(after.status, RunStatus::Passed, "{:?}", after.reason);
    let detail = store
        .run_detail(after.run_id.unwrap())
        .await
        .unwrap()
        .unwrap();
    let z: Vec<f64> = detail
        .measurements
        .iter()
        .filter(|m| m.step.starts_with("acceptance: "))
        .map(|m| m.value / m.u)
        .collect();
    assert_eq!(z.len(), 3 * (6 + 12) * 6);
    let mean_z2 = z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64;
    println!(
        "acceptance with the thermal model: {} residuals, mean z² {mean_z2:.3}",
        z.len()
    );
    // Printed, not asserted: the residuals' honesty at temperature is not established (the
    // closing note of issue 14 gives the measured mean z² per temperature).
    for round in ["", " at 32 °C", " at 50 °C"] {
        for triad in ["accel", "gyro"] {
            let z: Vec<f64> = detail
                .measurements
                .iter()
                .filter(|m| m.step.starts_with("acceptance: ") && m.name.starts_with(triad))
                .filter(|m| match round {
                    "" => !m.step.ends_with("°C"),
                    r => m.step.ends_with(r),
                })
                .map(|m| m.value / m.u)
                .collect();
            let z2 = z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64;
            println!("{triad}{round}: {} residuals, mean z² {z2:.2}", z.len());
        }
    }
}
