//! A token bucket per command key, so one client flooding a key cannot starve the graph or the
//! other keys. The buckets are bounded: keys past `max_keys` share one bucket, so a client that
//! invents a new key per message cannot grow memory either.

use std::collections::BTreeMap;
use std::time::Instant;

/// The key under which commands beyond `max_keys` distinct keys are counted.
pub const OTHER_KEYS: &str = "(other keys)";

struct Bucket {
    tokens: f64,
    refilled: Instant,
}

pub struct RateLimit {
    per_second: f64,
    burst: f64,
    max_keys: usize,
    buckets: BTreeMap<String, Bucket>,
    dropped: BTreeMap<String, u64>,
}

impl RateLimit {
    /// `per_second` sustained commands a key, up to `burst` at once; both must be > 0.
    pub fn new(per_second: f64, burst: u32, max_keys: usize) -> Option<Self> {
        (per_second.is_finite() && per_second > 0.0 && burst > 0 && max_keys > 0).then(|| Self {
            per_second,
            burst: f64::from(burst),
            max_keys,
            buckets: BTreeMap::new(),
            dropped: BTreeMap::new(),
        })
    }

    /// Whether a command on `key` may pass at `now`; a refused one is counted as dropped.
    pub fn allow(&mut self, key: &str, now: Instant) -> bool {
        let key = if self.buckets.contains_key(key) || self.buckets.len() < self.max_keys {
            key
        } else {
            OTHER_KEYS
        };
        let bucket = self.buckets.entry(key.to_owned()).or_insert(Bucket {
            tokens: self.burst,
            refilled: now,
        });
        let elapsed = now.saturating_duration_since(bucket.refilled).as_secs_f64();
        bucket.tokens = (bucket.tokens + elapsed * self.per_second).min(self.burst);
        bucket.refilled = now;
        if bucket.tokens >= 1.0 {
            bucket.tokens -= 1.0;
            true
        } else {
            *self.dropped.entry(key.to_owned()).or_default() += 1;
            false
        }
    }

    /// Commands dropped so far, per key.
    pub fn dropped(&self) -> &BTreeMap<String, u64> {
        &self.dropped
    }

    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_burst_passes_then_the_sustained_rate_and_keys_are_independent() {
        let mut limit = RateLimit::new(10.0, 5, 8).expect("valid");
        let start = Instant::now();
        let passed = (0..20).filter(|_| limit.allow("cmd/params", start)).count();
        assert_eq!(passed, 5);
        assert_eq!(limit.dropped()["cmd/params"], 15);
        assert!(
            limit.allow("cmd/optimize", start),
            "another key has its own bucket"
        );
        // One second later, ten more tokens, never more than the burst.
        let later = start + Duration::from_secs(1);
        let passed = (0..20).filter(|_| limit.allow("cmd/params", later)).count();
        assert_eq!(passed, 5);
        assert_eq!(limit.dropped_total(), 30);
    }

    #[test]
    fn invented_keys_share_one_bucket_past_the_bound() {
        let mut limit = RateLimit::new(1.0, 1, 4).expect("valid");
        let now = Instant::now();
        for i in 0..1000 {
            limit.allow(&format!("cmd/x{i}"), now);
        }
        assert!(limit.buckets.len() <= 5);
        assert_eq!(limit.dropped()[OTHER_KEYS], 995);
        assert!(RateLimit::new(f64::NAN, 1, 1).is_none());
        assert!(RateLimit::new(1.0, 0, 1).is_none());
    }
}
