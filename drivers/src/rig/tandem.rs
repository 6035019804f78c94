//! [`Tandem`]: two rigs moved in step, the first leading. For the simulated block with an
//! operator-prompt rig: the prompt asks the operator (or a test answering for one) and, once
//! confirmed, the simulated rig puts the simulated block where the operator was told to.

use async_trait::async_trait;

use super::{Orientation, RateCommand, Rig};
use crate::Result;

/// `lead` and `follow` moved in step: every command goes to `lead` first, then (if it
/// succeeded) to `follow`.
#[derive(Debug)]
pub struct Tandem<A, B> {
    lead: A,
    follow: B,
}

impl<A: Rig, B: Rig> Tandem<A, B> {
    /// Moves `follow` wherever `lead` is told to go.
    pub fn new(lead: A, follow: B) -> Self {
        Self { lead, follow }
    }
}

#[async_trait]
impl<A: Rig, B: Rig> Rig for Tandem<A, B> {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        self.lead.move_to(orientation).await?;
        self.follow.move_to(orientation).await
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        self.lead.set_rate(command).await?;
        self.follow.set_rate(command).await
    }

    async fn stop(&mut self) -> Result<()> {
        self.lead.stop().await?;
        self.follow.stop().await
    }

    async fn wait_settled(&mut self) -> Result<()> {
        self.lead.wait_settled().await?;
        self.follow.wait_settled().await
    }

    fn describe(&self) -> String {
        format!(
            "{} (moving {})",
            self.lead.describe(),
            self.follow.describe()
        )
    }
}
