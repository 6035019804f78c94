//! [`SimRig`]: a rig that moves the simulated block by setting its motion state directly.
//!
//! It shares a [`MotionHandle`] with one or more [`SimDevice`]s (attach before the device is
//! handed to a board or a firmware task); a command takes effect at the device's next
//! sample, so moves are instantaneous and `wait_settled` returns at once. Reaching the
//! simulated block over a pty with a positioner on another pty instead:
//! [`crate::mock::PtyPositionerServer`].

use async_trait::async_trait;

use super::{Orientation, RateCommand, Rig};
use crate::Result;
use crate::mock::SimDevice;
use crate::mock::motion::{MotionHandle, MotionSite, MotionState};

/// The simulated rig (see the module docs).
#[derive(Debug, Clone)]
pub struct SimRig {
    handle: MotionHandle,
    site: MotionSite,
    orientation: Orientation,
    rate: Option<RateCommand>,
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
        }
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
        self.handle.set(state);
    }
}

#[async_trait]
impl Rig for SimRig {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        self.orientation = *orientation;
        self.rate = None;
        self.publish();
        Ok(())
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        let command = RateCommand::new(command.axis, command.rate_rad_s)?;
        self.rate = Some(command);
        self.publish();
        Ok(())
    }

    async fn stop(&mut self) -> Result<()> {
        self.rate = None;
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
