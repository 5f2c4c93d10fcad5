//! The score's frame-to-frame noise σ̂: the median absolute difference of consecutive scores over
//! a window, scaled to a Gaussian σ. A slow change of the scene barely moves consecutive
//! differences, so σ̂ measures the noise, not the drift.

use std::collections::VecDeque;

#[derive(Debug, Clone)]
pub struct ScoreNoise {
    window: usize,
    recent: VecDeque<f64>,
}

impl ScoreNoise {
    /// Fewer than 5 scores cannot tell noise from chance; the window is at least that.
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(5),
            recent: VecDeque::new(),
        }
    }

    /// Adds a score; non-finite ones are left out.
    pub fn push(&mut self, value: f64) {
        if !value.is_finite() {
            return;
        }
        self.recent.push_back(value);
        while self.recent.len() > self.window {
            self.recent.pop_front();
        }
    }

    /// Starts over (the scene or the setting changed in a step).
    pub fn clear(&mut self) {
        self.recent.clear();
    }

    /// σ̂, or `None` until there are 5 scores.
    pub fn sigma(&self) -> Option<f64> {
        if self.recent.len() < 5 {
            return None;
        }
        let mut steps: Vec<f64> = self
            .recent
            .iter()
            .zip(self.recent.iter().skip(1))
            .map(|(a, b)| (b - a).abs())
            .collect();
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        // The difference of two independent draws has σ√2; the MAD of a Gaussian is 0.6745 σ.
        Some(1.4826 * median / std::f64::consts::SQRT_2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_of_gaussian_noise_on_a_slow_drift() {
        let mut noise = ScoreNoise::new(400);
        let mut rng = crate::rng::SplitMix64::new(3);
        for i in 0..400 {
            noise.push(100.0 + 0.01 * i as f64 + 2.0 * rng.next_normal());
        }
        let sigma = noise.sigma().expect("enough scores");
        assert!((sigma - 2.0).abs() < 0.3, "σ̂ {sigma}");
        noise.push(f64::NAN);
        assert!(noise.sigma().is_some());
        noise.clear();
        assert_eq!(noise.sigma(), None);
    }
}
