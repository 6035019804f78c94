//! The fault campaign of issue #9: disconnects, kill -9 and line corruption, measured.
//!
//! Shared by the `fault_campaign` example (the full campaign, `cargo run --example
//! fault_campaign`) and the station smoke test (`tests/station/campaign.rs`, tiny counts), so
//! the campaign cannot rot. Every random choice comes from one seed; each part returns a
//! [`PartReport`]: figures to print and checks that pass or fail.
//!
//! - [`disconnects`]: runs with a disconnect injected at a random point, across transports
//!   and procedures, into one SQLite file, then the database audit ([`audit`]);
//! - [`kills`]: the real `strapcal` binary killed with SIGKILL at random points;
//! - [`corruption`]: SAMPLES frames with random byte corruption through the host decoder.

pub mod audit;
pub mod corruption;
pub mod disconnects;
pub mod inject;
pub mod kills;

use std::fmt;

/// The station configuration of every campaign run: the quick settings of the station
/// tests (3 stages, short noise recording), so 100 runs take seconds, not hours.
pub const CAMPAIGN_CONFIG_TOML: &str = r#"
[link]
answer_timeout_ms = 300
sample_timeout_ms = 500
retries = 1

[channels]
stages = 3
pilot_cycles = 5
target_offset_u_v = 0.000001
min_cycles = 5
max_cycles = 40

[noise]
duration_s = 5.0
"#;

/// The campaign configuration, parsed.
pub fn campaign_config() -> anyhow::Result<strapcal::config::Config> {
    strapcal::config::Config::parse(CAMPAIGN_CONFIG_TOML)
}

/// One pass/fail check of a part.
#[derive(Debug, Clone)]
pub struct Check {
    /// What is checked.
    pub name: String,
    /// Whether it held.
    pub ok: bool,
    /// The measured value behind the verdict.
    pub detail: String,
}

impl Check {
    /// A check named `name` with verdict `ok` and what was measured.
    pub fn new(name: impl Into<String>, ok: bool, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            ok,
            detail: detail.into(),
        }
    }
}

/// What one part measured: figures (name, value) and checks.
#[derive(Debug, Clone, Default)]
pub struct PartReport {
    /// The part's title.
    pub title: String,
    /// Measured figures, in print order.
    pub figures: Vec<(String, String)>,
    /// Pass/fail checks.
    pub checks: Vec<Check>,
}

impl PartReport {
    /// An empty report titled `title`.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// Adds a figure.
    pub fn figure(&mut self, name: impl Into<String>, value: impl fmt::Display) {
        self.figures.push((name.into(), value.to_string()));
    }

    /// Adds a check.
    pub fn check(&mut self, name: impl Into<String>, ok: bool, detail: impl Into<String>) {
        self.checks.push(Check::new(name, ok, detail));
    }

    /// Whether every check held.
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.ok)
    }
}

impl fmt::Display for PartReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "## {}", self.title)?;
        let width = self
            .figures
            .iter()
            .map(|(n, _)| n.chars().count())
            .chain(self.checks.iter().map(|c| c.name.chars().count()))
            .max()
            .unwrap_or(0);
        for (name, value) in &self.figures {
            writeln!(f, "  {name:<width$}  {value}")?;
        }
        for c in &self.checks {
            let verdict = if c.ok { "ok  " } else { "FAIL" };
            writeln!(f, "  [{verdict}] {:<width$}  {}", c.name, c.detail)?;
        }
        Ok(())
    }
}

/// A small deterministic generator of per-item seeds: item `i` of a part gets
/// `splitmix64(seed ^ part ^ i)`, so a part's choices do not depend on the other parts' counts.
pub fn item_seed(seed: u64, part: u64, item: u64) -> u64 {
    splitmix64(seed ^ part.rotate_left(32) ^ item.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// SplitMix64 (Steele, Lea, Flood 2014): a bijective 64-bit mixer.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
