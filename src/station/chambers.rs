//! Opening the temperature chamber a [`ChamberChoice`] names: for a real board a chamber
//! controller on a serial port or a manual chamber (operator prompts); for a simulated block
//! its simulated chamber — directly, or served on a pseudo-terminal and spoken to by the
//! serial chamber driver (`docs/chamber.md`) — whose air the simulated block feels.

use anyhow::Context;
use async_trait::async_trait;
use strapcal_drivers::chamber::{
    Chamber, ChamberLimits, ChamberStatus, PromptChamber, PromptChamberSettings,
    SerialChamberSettings, SimChamber, open_serial_chamber,
};
use strapcal_drivers::mock::{AirHandle, AirSettings, PtyChamberServer, SimDevice};
use tokio::io::AsyncWriteExt;

use super::boards::KeepAlive;
use crate::config::Config;
use crate::selector::ChamberChoice;

/// The chamber `choice` names for a real board (`None`: no chamber).
pub async fn open_chamber(
    choice: &ChamberChoice,
    config: &Config,
) -> anyhow::Result<Option<Box<dyn Chamber>>> {
    Ok(match choice {
        ChamberChoice::Auto => None,
        ChamberChoice::Prompt => Some(Box::new(PromptChamber::stdio(prompt_settings(config)))),
        ChamberChoice::Serial { path, baud } => {
            let mut settings = SerialChamberSettings::default();
            if let Some(baud) = baud {
                settings.baud = *baud;
            }
            Some(Box::new(
                open_serial_chamber(path, &settings)
                    .await
                    .with_context(|| format!("opening the chamber on {path}"))?,
            ))
        }
        ChamberChoice::Sim | ChamberChoice::SimSerial => {
            anyhow::bail!("--chamber {choice} holds only a simulated block (mock:...)")
        }
    })
}

fn prompt_settings(config: &Config) -> PromptChamberSettings {
    PromptChamberSettings {
        probe_u_c: config.station.thermal.probe_u_c,
        ..PromptChamberSettings::default()
    }
}

/// The simulated chamber around the simulated `device` (its air starts at the block's
/// environment temperature), as `choice` asks; a pty server it needs is returned to be kept
/// alive. A manual chamber (`prompt`) around a simulated block is the operator's dialogue in
/// front of the simulated chamber ([`ManualSimChamber`]): what the operator confirms is what
/// the simulated chamber does, and the reading the operator types is the probe reading.
pub async fn mock_chamber(
    choice: &ChamberChoice,
    device: &mut SimDevice,
    config: &Config,
) -> anyhow::Result<(Box<dyn Chamber>, Option<KeepAlive>)> {
    let air = AirHandle::new(AirSettings {
        initial_c: device.spec().environment.temperature_c,
        ..AirSettings::default()
    });
    device.attach_air(&air);
    let probe_u_c = config.station.thermal.probe_u_c;
    let seed = device.spec().noise_seed ^ 0xC4A3_B1E7;
    let sim = SimChamber::new(air).with_probe(probe_u_c, seed);
    Ok(match choice {
        ChamberChoice::Auto | ChamberChoice::Sim => (Box::new(sim), None),
        ChamberChoice::SimSerial => {
            let server = PtyChamberServer::start(sim)?;
            let chamber =
                open_serial_chamber(server.path(), &SerialChamberSettings::default()).await?;
            (Box::new(chamber), Some(Box::new(server) as KeepAlive))
        }
        ChamberChoice::Prompt => (
            Box::new(ManualSimChamber {
                manual: PromptChamber::stdio(prompt_settings(config)),
                sim,
                display: tokio::io::stdout(),
            }),
            None,
        ),
        ChamberChoice::Serial { .. } => anyhow::bail!(
            "a simulated block is not in a real chamber (--chamber {choice}); use sim or \
             sim-serial"
        ),
    })
}

/// `--chamber prompt` around a simulated block: the manual chamber's operator dialogue
/// (`manual`, on stdin/stdout) in front of the simulated chamber whose air the block feels.
/// A setpoint or stop the operator confirms is then carried out by the simulated chamber;
/// before each reading is asked for, the simulated probe's reading is shown as the chamber's
/// display ("…: the chamber display reads 24.93 °C"), and the station takes what the operator
/// types, as with a real manual chamber. An abort or closed input is the manual chamber's
/// error, naming it.
struct ManualSimChamber<C> {
    manual: C,
    sim: SimChamber,
    display: tokio::io::Stdout,
}

#[async_trait]
impl<C: Chamber> Chamber for ManualSimChamber<C> {
    fn describe(&self) -> String {
        self.manual.describe()
    }

    fn limits(&self) -> ChamberLimits {
        self.manual.limits()
    }

    async fn set_setpoint(
        &mut self,
        setpoint_c: f64,
        ramp_c_per_min: Option<f64>,
    ) -> strapcal_drivers::Result<()> {
        self.manual.set_setpoint(setpoint_c, ramp_c_per_min).await?;
        self.sim.set_setpoint(setpoint_c, ramp_c_per_min).await
    }

    async fn status(&mut self) -> strapcal_drivers::Result<ChamberStatus> {
        let shown = self.sim.status().await?;
        let line = format!(
            "{}: the chamber display reads {:.2} °C\n",
            self.manual.describe(),
            shown.air_c
        );
        // The display is a courtesy: a failed write leaves the operator's dialogue to say so.
        if self.display.write_all(line.as_bytes()).await.is_ok() {
            let _ = self.display.flush().await;
        }
        self.manual.status().await
    }

    async fn stop(&mut self) -> strapcal_drivers::Result<()> {
        self.manual.stop().await?;
        self.sim.stop().await
    }
}
