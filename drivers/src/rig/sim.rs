//! [`SimRig`]: a rig that moves the simulated block by setting its motion state directly.
//!
//! It shares a [`MotionHandle`] with one or more [`SimDevice`]s (attach before the device is
//! handed to a board or a firmware task); a command takes effect at the device's next
//! sample, so moves are instantaneous and `wait_settled` returns at once. Reaching the
//! simulated block over a pty with a positioner on another pty instead:
//! [`crate::mock::PtyPositionerServer`].
//!
//! The table really turns ([`crate::mock::table`]): `set_rate` starts the table from rest,
//! ramping at [`TableImperfections::accel_rad_s2`], and the device integrates the block's
//! attitude sample by sample. `wait_settled` is where a real host waits out the ramp; the
//! simulated rig cannot wait in the board's time (with simulated pacing the board's clock
//! only runs while the host reads samples), so it jumps the table to the end of its ramp:
//! the samples a host records after `rotate` are those of a table turning steadily, as after
//! a real wait, and a host that records after `set_rate` alone sees the ramp. `stop` ramps
//! down the same way; the block then rests at the angle where the table stopped. The mean
//! model of earlier versions (no rotation within a revolution) is the explicit option
//! [`SimRig::with_mean_table`].
//!
//! Disturbances: [`SimRig::with_vibration_on_moves`] makes chosen moves vibrate (the state
//! published by those `move_to` calls carries vibration, until the next command), to test
//! the static detection of a procedure; [`SimRig::with_bump_on_rates`] knocks the table
//! during chosen rate steps, to test the motion test on a turning table.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use async_trait::async_trait;

use nalgebra::Unit;

use super::{Orientation, RateCommand, Rig};
use crate::Result;
use crate::mock::SimDevice;
use crate::mock::motion::{MotionHandle, MotionSite, MotionState};
use crate::mock::table::{TableBump, TableImperfections, TableMotion};

/// The simulated rig (see the module docs).
///
/// Clones share the motion handle and the count of `move_to` calls ([`SimRig::moves_made`]),
/// so a clone's moves count toward [`SimRig::with_vibration_on_moves`] as well; orientation
/// and rate are per clone (the last command of any clone is what the block feels).
#[derive(Debug, Clone)]
pub struct SimRig {
    handle: MotionHandle,
    site: MotionSite,
    orientation: Orientation,
    rate: Option<RateCommand>,
    moves_made: Arc<AtomicUsize>,
    vibration: Option<MoveVibration>,
    // Vibration of the state last published (rms m/s², rms rad/s).
    current_vibration: (f64, f64),
    table: TableImperfections,
    mean_table: bool,
    rates_made: Arc<AtomicUsize>,
    bumps: Option<(Vec<usize>, TableBump)>,
    // The table motion last published, if turning or stopping.
    turning: Option<TableMotion>,
}

/// Which moves vibrate, and how much.
#[derive(Debug, Clone, PartialEq)]
struct MoveVibration {
    moves: Vec<usize>,
    rms_mps2: f64,
    rms_rad_s: f64,
}

impl SimRig {
    /// A rig at `site`, block at rest level, Z up, X north; attach devices with
    /// [`SimRig::attach`] or share [`SimRig::handle`].
    pub fn new(site: MotionSite) -> Self {
        let orientation = Orientation::z_up_x_north();
        let state = MotionState::resting(&orientation.c_block_from_ned(), &site);
        Self {
            handle: MotionHandle::new(state),
            site,
            orientation,
            rate: None,
            moves_made: Arc::new(AtomicUsize::new(0)),
            vibration: None,
            current_vibration: (0.0, 0.0),
            table: TableImperfections::default(),
            mean_table: false,
            rates_made: Arc::new(AtomicUsize::new(0)),
            bumps: None,
            turning: None,
        }
    }

    /// The rig with the table's imperfections `table` (ramps, wobble, ripple) instead of
    /// the default (a 100 °/s² ramp, nothing else).
    pub fn with_table(mut self, table: TableImperfections) -> Self {
        self.table = table;
        self
    }

    /// The rig with the table model of earlier versions: a rate is the mean over whole
    /// revolutions (`MotionState::rotating_mean`), the block does not turn within one. For
    /// comparisons only; it hides what a real table does to short rate segments.
    pub fn with_mean_table(mut self) -> Self {
        self.mean_table = true;
        self
    }

    /// The rig with a disturbance: the k-th [`Rig::set_rate`] call (counted from 0 over this
    /// rig and its clones) with k in `rates` knocks the table with `bump`, timed from when
    /// the table turns steadily.
    pub fn with_bump_on_rates(mut self, rates: Vec<usize>, bump: TableBump) -> Self {
        self.bumps = Some((rates, bump));
        self
    }

    /// The rig with a disturbance: the k-th [`Rig::move_to`] call on it (counted from 0, over
    /// this rig and its clones; see [`SimRig::moves_made`]) with k in `moves` publishes a
    /// static state with vibration of `vibration_rms_mps2` (specific force) and
    /// `vibration_rms_rad_s` (angular rate) rms per axis
    /// ([`MotionState::vibration_rms_mps2`]), which lasts until the next `move_to`,
    /// `set_rate` or `stop`. Other moves, rates and stops publish states without vibration.
    pub fn with_vibration_on_moves(
        mut self,
        moves: Vec<usize>,
        vibration_rms_mps2: f64,
        vibration_rms_rad_s: f64,
    ) -> Self {
        self.vibration = Some(MoveVibration {
            moves,
            rms_mps2: vibration_rms_mps2,
            rms_rad_s: vibration_rms_rad_s,
        });
        self
    }

    /// How many `move_to` calls this rig (and its clones) have made.
    pub fn moves_made(&self) -> usize {
        self.moves_made.load(Ordering::SeqCst)
    }

    /// A rig for `device` at the latitude of its block description (g = 9.81 m/s²),
    /// attached to it.
    pub fn for_device(device: &mut SimDevice) -> Self {
        let rig = Self::new(MotionSite::from_environment(&device.spec().environment));
        rig.attach(device);
        rig
    }

    /// Lets this rig move `device` (as well as any already attached).
    pub fn attach(&self, device: &mut SimDevice) {
        device.attach_motion(&self.handle);
    }

    /// The shared motion state handle.
    pub fn handle(&self) -> &MotionHandle {
        &self.handle
    }

    /// The site (latitude, local g) the motion is computed for.
    pub fn site(&self) -> MotionSite {
        self.site
    }

    /// The orientation last moved to.
    pub fn orientation(&self) -> Orientation {
        self.orientation
    }

    /// The table rate, if turning.
    pub fn rate(&self) -> Option<RateCommand> {
        self.rate
    }

    fn publish(&mut self) {
        let c = self.orientation.c_block_from_ned();
        self.turning = None;
        let state = match self.rate {
            Some(rate) if self.mean_table => {
                MotionState::rotating_mean(&c, &rate.rate_vector_block_rad_s(), &self.site)
            }
            Some(rate) if rate.rate_rad_s != 0.0 => {
                let k = self.rates_made.fetch_add(1, Ordering::SeqCst);
                let mut imperfections = self.table;
                if let Some((rates, bump)) = &self.bumps
                    && rates.contains(&k)
                {
                    imperfections.bump = Some(*bump);
                }
                let motion = TableMotion {
                    c_start: c,
                    axis_block: Unit::new_normalize(rate.rate_vector_block_rad_s()),
                    rate_rad_s: rate.rate_rad_s.abs(),
                    start_rate_rad_s: 0.0,
                    start_angle_rad: 0.0,
                    site: self.site,
                    imperfections,
                };
                self.turning = Some(motion);
                MotionState::on_table(motion)
            }
            _ => MotionState::resting(&c, &self.site),
        };
        let (rms_mps2, rms_rad_s) = self.current_vibration;
        self.handle.set(state.with_vibration(rms_mps2, rms_rad_s));
    }

    /// Publishes `motion` as the table's new motion.
    fn publish_table(&mut self, motion: TableMotion) {
        self.turning = Some(motion);
        self.handle.set(MotionState::on_table(motion));
    }

    /// Where the table is now: (angle, rate) from the device's readout, or the start of
    /// the motion if no device has integrated it yet.
    fn table_now(&self, motion: &TableMotion) -> (f64, f64, bool) {
        match self.handle.table_readout() {
            Some(r) => (r.angle_rad, r.rate_rad_s, r.steady),
            None => (
                motion.start_angle_rad,
                motion.start_rate_rad_s,
                motion.start_rate_rad_s == motion.rate_rad_s,
            ),
        }
    }
}

#[async_trait]
impl Rig for SimRig {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        self.orientation = *orientation;
        self.rate = None;
        let k = self.moves_made.fetch_add(1, Ordering::SeqCst);
        self.current_vibration = match &self.vibration {
            Some(v) if v.moves.contains(&k) => (v.rms_mps2, v.rms_rad_s),
            _ => (0.0, 0.0),
        };
        self.publish();
        Ok(())
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        let command = RateCommand::new(command.axis, command.rate_rad_s)?;
        self.rate = Some(command);
        self.current_vibration = (0.0, 0.0);
        self.publish();
        Ok(())
    }

    async fn stop(&mut self) -> Result<()> {
        self.rate = None;
        self.current_vibration = (0.0, 0.0);
        match self.turning {
            // The table ramps down from where it is; the block then rests there.
            Some(motion) => {
                let (angle, rate, _) = self.table_now(&motion);
                self.publish_table(TableMotion {
                    rate_rad_s: 0.0,
                    start_rate_rad_s: rate,
                    start_angle_rad: angle,
                    imperfections: TableImperfections {
                        bump: None,
                        ..motion.imperfections
                    },
                    ..motion
                });
            }
            None => self.publish(),
        }
        Ok(())
    }

    async fn wait_settled(&mut self) -> Result<()> {
        // The ramp is waited out: the table jumps to its end (module docs).
        if let Some(motion) = self.turning {
            let (angle, rate, steady) = self.table_now(&motion);
            if !steady {
                let rest = TableMotion {
                    start_rate_rad_s: rate,
                    start_angle_rad: angle,
                    ..motion
                };
                self.publish_table(motion.steady_from(angle + rest.ramp_angle_rad()));
            }
        }
        Ok(())
    }

    fn describe(&self) -> String {
        format!(
            "sim (latitude {:.3}°{})",
            self.site.latitude_deg,
            if self.mean_table { ", mean table" } else { "" }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::BlockAxis;

    fn site() -> MotionSite {
        MotionSite {
            latitude_deg: 55.0,
            local_g_mps2: 9.81,
        }
    }

    fn vibration(rig: &SimRig) -> (f64, f64) {
        let s = rig.handle().get();
        (s.vibration_rms_mps2, s.vibration_rms_rad_s)
    }

    #[tokio::test]
    async fn chosen_moves_vibrate_until_the_next_command() {
        let mut rig = SimRig::new(site()).with_vibration_on_moves(vec![1, 3], 0.2, 0.01);
        assert_eq!((rig.moves_made(), vibration(&rig)), (0, (0.0, 0.0)));
        let x_up = Orientation::face_up(BlockAxis::X, true);
        rig.move_to(&x_up).await.unwrap();
        assert_eq!((rig.moves_made(), vibration(&rig)), (1, (0.0, 0.0)));
        rig.move_to(&x_up).await.unwrap();
        assert_eq!((rig.moves_made(), vibration(&rig)), (2, (0.2, 0.01)));
        // The vibrating state is the static state at that orientation, plus vibration.
        let still = MotionState::resting(&x_up.c_block_from_ned(), &site());
        assert_eq!(rig.handle().get(), still.with_vibration(0.2, 0.01));
        rig.stop().await.unwrap();
        assert_eq!(vibration(&rig), (0.0, 0.0));
        rig.move_to(&x_up).await.unwrap();
        assert_eq!((rig.moves_made(), vibration(&rig)), (3, (0.0, 0.0)));
        // Clones share the count: the clone's move is move 3.
        let mut clone = rig.clone();
        clone.move_to(&x_up).await.unwrap();
        assert_eq!((rig.moves_made(), vibration(&rig)), (4, (0.2, 0.01)));
        let rate = RateCommand::new(BlockAxis::Z, 0.1).unwrap();
        clone.set_rate(&rate).await.unwrap();
        assert_eq!(vibration(&rig), (0.0, 0.0));
        rig.move_to(&x_up).await.unwrap();
        assert_eq!((rig.moves_made(), vibration(&rig)), (5, (0.0, 0.0)));
    }

    #[tokio::test]
    async fn without_the_option_nothing_vibrates() {
        let mut rig = SimRig::new(site());
        for _ in 0..3 {
            rig.position(&Orientation::z_up_x_north()).await.unwrap();
            assert_eq!(vibration(&rig), (0.0, 0.0));
        }
        assert_eq!(rig.moves_made(), 3);
    }
}
