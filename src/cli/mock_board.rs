//! `strapcal mock-board`: the simulated block in a process of its own, as real hardware is.
//!
//! With `--pty` it serves three pseudo-terminals and prints one line per pty on stdout,
//! `board: PATH`, `positioner: PATH`, `chamber: PATH`: the board (protocol v1/v2), the
//! simulated positioner / rate table that moves this block (docs/rig.md) and the simulated
//! chamber whose air it sits in (docs/chamber.md). A station reaches them as it reaches
//! hardware (`calibrate --port BOARD --rig serial:POSITIONER --chamber serial:CHAMBER`), and
//! the block keeps its NVM (coefficients and model slots) between runs until the process
//! ends. With `--can-slcan-pty` it prints the path of the slcan adapter only.

use std::process::ExitCode;

use anyhow::Context;
use strapcal_drivers::chamber::SimChamber;
use strapcal_drivers::mock::{
    AirHandle, AirSettings, BlockSpec, Pacing, PtyBoardServer, PtyChamberServer,
    PtyPositionerServer, SimDevice, SimPositioner, SlcanBlockServer,
};
use strapcal_drivers::rig::SimRig;

use crate::config::Config;
use crate::station::boards;

/// Serves `spec` as `mock-board` does until Ctrl-C (or the host unplugs it).
pub async fn serve(
    spec: BlockSpec,
    config: &Config,
    pacing: Pacing,
    can_slcan_node: Option<u8>,
) -> anyhow::Result<ExitCode> {
    let serial = spec.serial.clone();
    if let Some(node_id) = can_slcan_node {
        let server = SlcanBlockServer::start(SimDevice::new(spec), node_id)?;
        println!("{}", server.path());
        eprintln!(
            "strapcal: simulated block {serial} as CANopen node {node_id} behind an slcan adapter on {} (Ctrl-C to stop)",
            server.path()
        );
        let _ = tokio::signal::ctrl_c().await;
        return Ok(ExitCode::SUCCESS);
    }
    let mut device = SimDevice::new(spec);
    // The positioner moves this block: it drives the motion the device samples.
    let sim = SimRig::new(boards::mock_site(config));
    sim.attach(&mut device);
    let positioner =
        PtyPositionerServer::start(SimPositioner::new().drive(sim.handle().clone(), sim.site()))?;
    // The chamber's air is the air the block feels.
    let air = AirHandle::new(AirSettings {
        initial_c: device.spec().environment.temperature_c,
        ..AirSettings::default()
    });
    device.attach_air(&air);
    let seed = device.spec().noise_seed ^ 0xC4A3_B1E7;
    let chamber = PtyChamberServer::start(
        SimChamber::new(air).with_probe(config.station.thermal.probe_u_c, seed),
    )?;
    let server = PtyBoardServer::start(device, pacing)?;
    println!("board: {}", server.path());
    println!("positioner: {}", positioner.path());
    println!("chamber: {}", chamber.path());
    eprintln!(
        "strapcal: simulated block {serial} on {}, its positioner on {}, its chamber on {} (Ctrl-C to stop)",
        server.path(),
        positioner.path(),
        chamber.path()
    );
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        result = server.wait() => result.context("simulated block stopped")?,
    }
    drop(positioner);
    drop(chamber);
    Ok(ExitCode::SUCCESS)
}
