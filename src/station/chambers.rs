//! Opening the temperature chamber a [`ChamberChoice`] names: for a real board a chamber
//! controller on a serial port or a manual chamber (operator prompts); for a simulated block
//! its simulated chamber — directly, or served on a pseudo-terminal and spoken to by the
//! serial chamber driver (`docs/chamber.md`) — whose air the simulated block feels.

use anyhow::Context;
use strapcal_drivers::chamber::{
    Chamber, PromptChamber, PromptChamberSettings, SerialChamberSettings, SimChamber,
    open_serial_chamber,
};
use strapcal_drivers::mock::{AirHandle, AirSettings, PtyChamberServer, SimDevice};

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
/// alive. A manual chamber (`prompt`) around a simulated block is refused: nothing would
/// move the simulated air.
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
        ChamberChoice::Prompt | ChamberChoice::Serial { .. } => anyhow::bail!(
            "a simulated block is not in a real chamber (--chamber {choice}); use sim or \
             sim-serial"
        ),
    })
}
