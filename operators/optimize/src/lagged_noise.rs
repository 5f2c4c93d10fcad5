//! σ̂ of the real scores as of a fixed number of frames behind the current frame.
//!
//! The score of frame n comes from another node, and whether it arrives before or after frame
//! n + 1 depends on the machine's load. A σ̂ made of "the scores that have arrived" therefore
//! differs run to run, and with it the apply threshold and the tie margin: the same seed gave a
//! different mission. Here the scores of frames up to n − `lag_frames` join σ̂ when frame n
//! arrives, in frame order. The score node scores frames in order, so once a score of frame
//! n − `lag_frames` or later has come, σ̂ at frame n is the same on any machine
//! ([`LaggedNoise::ready_for`]); where a frame may wait for that (lockstep experiments), missions
//! reproduce.

use std::collections::BTreeMap;

use nighthawk_bayesopt::ScoreNoise;

#[derive(Debug)]
pub(crate) struct LaggedNoise {
    noise: ScoreNoise,
    lag_frames: u64,
    /// Scores not yet due, by frame.
    waiting: BTreeMap<u64, f64>,
    /// Waiting scores beyond this many are due at once: scores numbered far ahead of the frames
    /// (another stream wired to `scores`) must not pile up.
    max_waiting: usize,
    last_frame: Option<u64>,
}

impl LaggedNoise {
    pub(crate) fn new(window: usize, lag_frames: u32) -> Self {
        let lag_frames = u64::from(lag_frames);
        Self {
            noise: ScoreNoise::new(window),
            lag_frames,
            waiting: BTreeMap::new(),
            max_waiting: window.saturating_add(lag_frames as usize).max(1) * 4,
            last_frame: None,
        }
    }

    /// The score of frame `frame_seq`.
    pub(crate) fn push(&mut self, frame_seq: u64, value: f64) {
        self.waiting.insert(frame_seq, value);
        while self.waiting.len() > self.max_waiting {
            if let Some((_, oldest)) = self.waiting.pop_first() {
                self.noise.push(oldest);
            }
        }
    }

    /// Whether σ̂ at frame `seq` has all its scores: one of frame `seq − lag_frames` or later
    /// has come (scores come in frame order; a frame never scored has none to wait for).
    pub(crate) fn ready_for(&self, seq: u64) -> bool {
        seq.checked_sub(self.lag_frames)
            .is_none_or(|due| self.waiting.range(due..).next().is_some())
    }

    /// Frame `seq` arrives: the scores of frames up to `seq − lag_frames` join σ̂. Returns
    /// whether they were all there ([`LaggedNoise::ready_for`]).
    pub(crate) fn at_frame(&mut self, seq: u64) -> bool {
        if self.last_frame.is_some_and(|last| seq < last) {
            // The camera numbers its frames again: what waits belongs to the old numbering.
            for value in std::mem::take(&mut self.waiting).into_values() {
                self.noise.push(value);
            }
        }
        self.last_frame = Some(seq);
        let ready = self.ready_for(seq);
        if let Some(due) = seq.checked_sub(self.lag_frames) {
            let later = self.waiting.split_off(&(due + 1));
            for value in std::mem::replace(&mut self.waiting, later).into_values() {
                self.noise.push(value);
            }
        }
        ready
    }

    pub(crate) fn sigma(&self) -> Option<f64> {
        self.noise.sigma()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Flat scores with a spike now and then: σ̂ over 5 scores is above 0 only while a spike
    /// sits inside the window, so when a spike joins σ̂ shows.
    fn score(seq: u64) -> f64 {
        if seq % 17 == 5 {
            200.0
        } else {
            100.0
        }
    }

    /// The σ̂ each frame sees when the score of frame n arrives `delays[n]` frames after it
    /// (in frame order, as the score node sends them), and how many frames saw an incomplete σ̂.
    fn sigmas(delays: &[u64], lag: u32) -> (Vec<Option<f64>>, usize) {
        let mut noise = LaggedNoise::new(5, lag);
        let frames = delays.len() as u64;
        let mut seen = Vec::new();
        let mut incomplete = 0;
        // Up to the frame that needs the last score.
        for seq in 0..frames + u64::from(lag) {
            for (scored, delay) in delays.iter().enumerate() {
                if scored as u64 + delay == seq {
                    noise.push(scored as u64, score(scored as u64));
                }
            }
            if !noise.at_frame(seq) {
                incomplete += 1;
            }
            seen.push(noise.sigma());
        }
        (seen, incomplete)
    }

    /// Each score at least as late as the one before: the score node works in frame order.
    fn in_order(delays: impl Iterator<Item = u64>) -> Vec<u64> {
        let mut arrival = 0;
        delays
            .enumerate()
            .map(|(n, delay)| {
                arrival = arrival.max(n as u64 + delay);
                arrival - n as u64
            })
            .collect()
    }

    #[test]
    fn sigma_does_not_depend_on_when_scores_arrive_within_the_lag() {
        let prompt: Vec<u64> = vec![0; 60];
        let jittered = in_order((0..60).map(|n| [1, 3, 0, 2, 4][n % 5]));
        let (a, incomplete_a) = sigmas(&prompt, 4);
        let (b, incomplete_b) = sigmas(&jittered, 4);
        assert_eq!((incomplete_a, incomplete_b), (0, 0));
        assert_eq!(a, b);
        assert!(a.iter().any(|s| s.is_some_and(|s| s > 0.0)));
        // Without the lag the same jitter moves σ̂, and says so: what the lag is for.
        let (a, _) = sigmas(&prompt, 0);
        let (b, incomplete_b) = sigmas(&jittered, 0);
        assert!(incomplete_b > 0);
        assert_ne!(a, b);
    }

    #[test]
    fn a_score_later_than_the_lag_is_used_and_reported() {
        let mut noise = LaggedNoise::new(5, 2);
        let mut complete = Vec::new();
        for seq in 0..=25 {
            if seq < 22 {
                noise.push(seq, 100.0);
            }
            if seq == 25 {
                noise.push(22, 200.0);
                noise.push(23, 100.0);
            }
            complete.push(noise.at_frame(seq));
        }
        // Frame 24 needed the score of frame 22, which came at frame 25.
        assert_eq!(complete.iter().filter(|c| !**c).count(), 1);
        assert!(!complete[24]);
        assert!(
            noise.sigma().is_some_and(|s| s > 0.0),
            "the late spike joined σ̂"
        );
    }

    #[test]
    fn a_frame_that_was_never_scored_is_not_waited_for() {
        let mut noise = LaggedNoise::new(5, 2);
        noise.push(9, 100.0);
        assert!(
            noise.ready_for(10),
            "no score of frame 8 will come once frame 9's has"
        );
    }

    #[test]
    fn scores_far_ahead_of_the_frames_do_not_pile_up() {
        let mut noise = LaggedNoise::new(5, 2);
        for seq in 1_000..2_000 {
            noise.push(seq, score(seq));
        }
        assert!(noise.waiting.len() <= noise.max_waiting);
        assert!(noise.sigma().is_some(), "the oldest joined σ̂");
    }

    #[test]
    fn a_camera_that_numbers_again_restarts_the_clock() {
        let mut noise = LaggedNoise::new(5, 2);
        for seq in 100..110 {
            noise.push(seq, 100.0);
            noise.at_frame(seq);
        }
        noise.at_frame(0);
        assert!(noise.waiting.is_empty());
        assert!(!noise.ready_for(5));
    }
}
