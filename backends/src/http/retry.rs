//! Retry timing: exponential backoff with jitter, and the server's retry-after.

use std::time::Duration;

use scenes::variation::SplitMix64;

/// Retries, backoff and timeouts of an HTTP backend.
#[derive(Clone, Debug)]
pub struct RetrySettings {
    /// Retries after the first attempt.
    pub max_retries: u32,
    /// Per-attempt timeout (connect to last byte).
    pub timeout: Duration,
    /// First backoff delay.
    pub base_delay: Duration,
    /// Largest backoff delay.
    pub max_delay: Duration,
    /// Largest wait a server's retry-after may ask for.
    pub retry_after_max: Duration,
}

impl Default for RetrySettings {
    fn default() -> Self {
        RetrySettings {
            max_retries: 6,
            timeout: Duration::from_secs(180),
            base_delay: Duration::from_millis(1000),
            max_delay: Duration::from_secs(60),
            retry_after_max: Duration::from_secs(300),
        }
    }
}

/// The wait before retry `attempt` (0-based): base·2^attempt capped at the maximum, times a
/// jitter in [0.5, 1) so that concurrent searches do not retry in lockstep.
pub fn backoff_delay(s: &RetrySettings, attempt: u32, seed: u64) -> Duration {
    let exp = (s.base_delay.as_secs_f64() * 2f64.powi(attempt.min(30) as i32))
        .min(s.max_delay.as_secs_f64());
    // The seed, not the clock, decides the jitter.
    let u = SplitMix64::new(seed ^ u64::from(attempt).wrapping_mul(0x2545_F491_4F6C_DD1D)).unit();
    Duration::from_secs_f64(exp * (0.5 + 0.5 * u))
}

/// The server's requested wait: `retry-after-ms` (OpenAI) or `retry-after` in seconds.
/// An HTTP-date retry-after is ignored (the backoff applies).
pub fn parse_retry_after(h: &reqwest::header::HeaderMap) -> Option<Duration> {
    let num = |name: &str| {
        h.get(name)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|x| x.is_finite() && *x >= 0.0)
    };
    if let Some(ms) = num("retry-after-ms") {
        return Some(Duration::from_secs_f64(ms / 1000.0));
    }
    num("retry-after").map(Duration::from_secs_f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_cap_with_jitter_in_the_upper_half() {
        let s = RetrySettings {
            base_delay: Duration::from_millis(100),
            max_delay: Duration::from_millis(1000),
            ..RetrySettings::default()
        };
        for attempt in 0..8 {
            let full = (0.1 * 2f64.powi(attempt as i32)).min(1.0);
            for seed in 0..50 {
                let d = backoff_delay(&s, attempt, seed).as_secs_f64();
                assert!(d >= 0.5 * full - 1e-12 && d < full, "{attempt} {seed}: {d}");
            }
        }
        // Deterministic under the seed, and the seed matters.
        assert_eq!(backoff_delay(&s, 3, 7), backoff_delay(&s, 3, 7));
        let spread: std::collections::BTreeSet<_> =
            (0..20).map(|seed| backoff_delay(&s, 3, seed)).collect();
        assert!(spread.len() > 15);
    }

    #[test]
    fn retry_after_in_seconds_or_milliseconds() {
        let mut h = reqwest::header::HeaderMap::new();
        assert_eq!(parse_retry_after(&h), None);
        h.insert("retry-after", "2".parse().unwrap());
        assert_eq!(parse_retry_after(&h), Some(Duration::from_secs(2)));
        h.insert("retry-after-ms", "250".parse().unwrap());
        assert_eq!(parse_retry_after(&h), Some(Duration::from_millis(250)));
        let mut d = reqwest::header::HeaderMap::new();
        d.insert(
            "retry-after",
            "Wed, 21 Oct 2015 07:28:00 GMT".parse().unwrap(),
        );
        assert_eq!(parse_retry_after(&d), None);
    }
}
