//! Retry timing: exponential backoff with jitter, the server's retry-after, and the deadline
//! every wait counts against.

use std::time::{Duration, Instant, SystemTime};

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
    /// When every call must be over (the search's wall-time budget): no attempt runs past it
    /// and no wait is begun that would end after it.
    pub deadline: Option<Instant>,
}

impl Default for RetrySettings {
    fn default() -> Self {
        RetrySettings {
            max_retries: 6,
            timeout: Duration::from_secs(180),
            base_delay: Duration::from_millis(1000),
            max_delay: Duration::from_secs(60),
            retry_after_max: Duration::from_secs(300),
            deadline: None,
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

/// The server's requested wait, at most `max`: `retry-after-ms` (OpenAI), or `retry-after` as
/// seconds or as an HTTP date (RFC 9110; a date in the past asks for no wait). Anything else
/// (negative, not a number, not a date) is ignored and the backoff applies.
pub fn parse_retry_after(
    h: &reqwest::header::HeaderMap,
    now: SystemTime,
    max: Duration,
) -> Option<Duration> {
    let text = |name: &str| h.get(name).and_then(|v| v.to_str().ok()).map(str::trim);
    // Clamped as a float first: `Duration::from_secs_f64` panics past u64::MAX seconds.
    let seconds = |x: f64| {
        (x.is_finite() && x >= 0.0).then(|| Duration::from_secs_f64(x.min(max.as_secs_f64())))
    };
    if let Some(ms) = text("retry-after-ms").and_then(|v| v.parse::<f64>().ok()) {
        return seconds(ms / 1000.0);
    }
    let v = text("retry-after")?;
    if let Ok(s) = v.parse::<f64>() {
        return seconds(s);
    }
    let at = httpdate::parse_http_date(v).ok()?;
    Some(at.duration_since(now).unwrap_or(Duration::ZERO).min(max))
}

/// The time left before `deadline`, if there is one (zero once it has passed).
pub fn time_left(deadline: Option<Instant>) -> Option<Duration> {
    deadline.map(|d| d.saturating_duration_since(Instant::now()))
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

    fn headers(pairs: &[(&'static str, &str)]) -> reqwest::header::HeaderMap {
        let mut h = reqwest::header::HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn retry_after_in_seconds_milliseconds_or_an_http_date_is_clamped() {
        let max = Duration::from_secs(300);
        let now = httpdate::parse_http_date("Wed, 21 Oct 2015 07:28:00 GMT").unwrap();
        let p = |pairs: &[(&'static str, &str)]| parse_retry_after(&headers(pairs), now, max);
        assert_eq!(p(&[]), None);
        assert_eq!(p(&[("retry-after", "2")]), Some(Duration::from_secs(2)));
        assert_eq!(
            p(&[("retry-after", "2"), ("retry-after-ms", "250")]),
            Some(Duration::from_millis(250))
        );
        // Dates: in the future (90 s), in the past (no wait), in the far future (clamped).
        assert_eq!(
            p(&[("retry-after", "Wed, 21 Oct 2015 07:29:30 GMT")]),
            Some(Duration::from_secs(90))
        );
        assert_eq!(
            p(&[("retry-after", "Tue, 20 Oct 2015 07:28:00 GMT")]),
            Some(Duration::ZERO)
        );
        assert_eq!(
            p(&[("retry-after", "Fri, 31 Dec 9999 23:59:59 GMT")]),
            Some(max)
        );
        // Huge numbers are clamped instead of panicking; nonsense is ignored.
        for huge in ["1e20", "18446744073709551616", "1e308"] {
            assert_eq!(p(&[("retry-after", huge)]), Some(max), "{huge}");
            assert_eq!(p(&[("retry-after-ms", huge)]), Some(max), "{huge}");
        }
        for junk in [
            "-1",
            "NaN",
            "inf",
            "soon",
            "Wed, 99 Oct 2015 07:28:00 GMT",
            "",
        ] {
            assert_eq!(p(&[("retry-after", junk)]), None, "{junk}");
        }
    }

    #[test]
    fn no_retry_after_value_panics_or_exceeds_the_cap() {
        let max = Duration::from_millis(1500);
        let now = SystemTime::now();
        // Every number format the parser accepts, across the magnitudes of f64.
        let mut values: Vec<String> = (-320..=308)
            .step_by(7)
            .flat_map(|e| {
                [
                    format!("1e{e}"),
                    format!("-3.7e{e}"),
                    format!("{}", 10f64.powi(e)),
                ]
            })
            .collect();
        values.extend(["0", "0.0", "00000", "1_000", "0x10", "+5", " 7 "].map(String::from));
        for v in &values {
            for name in ["retry-after", "retry-after-ms"] {
                let Ok(hv) = v.parse() else { continue };
                let mut h = reqwest::header::HeaderMap::new();
                h.insert(name, hv);
                if let Some(d) = parse_retry_after(&h, now, max) {
                    assert!(d <= max, "{name}: {v} gave {d:?}");
                }
            }
        }
    }
}
