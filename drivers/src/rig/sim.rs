//! [`SimRig`]: a rig that moves the simulated block by setting its motion state directly.
//!
//! It shares a [`MotionHandle`] with one or more [`SimDevice`]s (attach before the device is
//! handed to a board or a firmware task); a command takes effect at the device's next
//! sample, so moves are instantaneous and `wait_settled` returns at once. Reaching the
//! simulated block over a pty with a positioner on another pty instead:
//! [`crate::mock::PtyPositionerServer`].
//!
//! Disturbances: [`SimRig::with_vibration_on_moves`] makes chosen moves vibrate (the state
//! published by those `move_to` calls carries vibration, until the next command), to test
//! the static detection of a procedure.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use async_trait::async_trait;

use super::{Orientation, RateCommand, Rig};
use crate::Result;
use crate::mock::SimDevice;
use crate::mock::motion::{MotionHandle, MotionSite, MotionState};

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
        }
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

    fn publish(&self) {
        let c = self.orientation.c_block_from_ned();
        let state = match self.rate {
            Some(rate) => MotionState::rotating(&c, &rate.rate_vector_block_rad_s(), &self.site),
            None => MotionState::resting(&c, &self.site),
        };
        let (rms_mps2, rms_rad_s) = self.current_vibration;
        self.handle.set(state.with_vibration(rms_mps2, rms_rad_s));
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
        self.publish();
        Ok(())
    }

    async fn wait_settled(&mut self) -> Result<()> {
        Ok(())
    }

    fn describe(&self) -> String {
        format!("sim (latitude {:.3}°)", self.site.latitude_deg)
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
