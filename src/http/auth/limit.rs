//! The login rate limiter: failed logins counted in memory per client IP and per user name.
//!
//! A key with [`LoginLimiter::max_failures`] failures within the last
//! [`LoginLimiter::window`] is refused (`429` + `Retry-After`) before any password is hashed,
//! so a guessing client can neither try more passwords nor make the station burn CPU on
//! argon2. A successful login clears its keys. The state is lost on restart, which is fine
//! for a limiter.

use std::collections::{HashMap, VecDeque};
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Keys beyond which the map is swept of keys with no failure left in the window.
const SWEEP_ABOVE_KEYS: usize = 4096;

/// What a failure is counted against.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) enum LimitKey {
    /// The client's address (all clients behind one proxy share it).
    Ip(IpAddr),
    /// The user name tried (lower-cased).
    Name(String),
}

/// Failed logins per key within a sliding window.
#[derive(Debug)]
pub struct LoginLimiter {
    max_failures: usize,
    window: Duration,
    failures: Mutex<HashMap<LimitKey, VecDeque<Instant>>>,
}

impl Default for LoginLimiter {
    /// 5 failures per 5 minutes.
    fn default() -> Self {
        Self::new(5, Duration::from_secs(5 * 60))
    }
}

impl LoginLimiter {
    /// At most `max_failures` failed logins per key within `window`.
    pub fn new(max_failures: usize, window: Duration) -> Self {
        Self {
            max_failures: max_failures.max(1),
            window,
            failures: Mutex::new(HashMap::new()),
        }
    }

    /// Failures a key may have within the window before it is refused.
    pub fn max_failures(&self) -> usize {
        self.max_failures
    }

    /// The sliding window.
    pub fn window(&self) -> Duration {
        self.window
    }

    /// `Err(wait)` if any of `keys` is refused now, `wait` being how long until it is not.
    pub(crate) fn check(&self, keys: &[LimitKey]) -> Result<(), Duration> {
        let now = Instant::now();
        let mut failures = self.lock();
        let mut wait = Duration::ZERO;
        for key in keys {
            if let Some(times) = failures.get_mut(key) {
                prune(times, now, self.window);
                if times.len() >= self.max_failures {
                    // The oldest failure still counted leaves the window first.
                    let oldest = times[times.len() - self.max_failures];
                    wait = wait.max(self.window.saturating_sub(now - oldest));
                }
            }
        }
        if wait.is_zero() { Ok(()) } else { Err(wait) }
    }

    /// Counts a failed login against each of `keys`.
    pub(crate) fn record_failure(&self, keys: &[LimitKey]) {
        let now = Instant::now();
        let mut failures = self.lock();
        if failures.len() > SWEEP_ABOVE_KEYS {
            failures.retain(|_, times| {
                prune(times, now, self.window);
                !times.is_empty()
            });
        }
        for key in keys {
            let times = failures.entry(key.clone()).or_default();
            prune(times, now, self.window);
            times.push_back(now);
            while times.len() > self.max_failures {
                times.pop_front();
            }
        }
    }

    /// Clears the failures of `keys` (after a successful login).
    pub(crate) fn reset(&self, keys: &[LimitKey]) {
        let mut failures = self.lock();
        for key in keys {
            failures.remove(key);
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<LimitKey, VecDeque<Instant>>> {
        // A panic while holding the lock leaves counts that are still counts.
        self.failures
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

fn prune(times: &mut VecDeque<Instant>, now: Instant, window: Duration) {
    while times.front().is_some_and(|t| now - *t >= window) {
        times.pop_front();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trips_after_max_failures_and_resets() {
        let limiter = LoginLimiter::new(3, Duration::from_secs(60));
        let keys = [LimitKey::Name("bob".into())];
        for _ in 0..3 {
            assert!(limiter.check(&keys).is_ok());
            limiter.record_failure(&keys);
        }
        let wait = limiter.check(&keys).unwrap_err();
        assert!(wait > Duration::from_secs(50) && wait <= Duration::from_secs(60));
        assert!(limiter.check(&[LimitKey::Name("alice".into())]).is_ok());
        limiter.reset(&keys);
        assert!(limiter.check(&keys).is_ok());
    }

    #[test]
    fn failures_leave_the_window() {
        let limiter = LoginLimiter::new(1, Duration::from_millis(20));
        let keys = [LimitKey::Ip(IpAddr::from([127, 0, 0, 1]))];
        limiter.record_failure(&keys);
        assert!(limiter.check(&keys).is_err());
        std::thread::sleep(Duration::from_millis(30));
        assert!(limiter.check(&keys).is_ok());
    }
}
