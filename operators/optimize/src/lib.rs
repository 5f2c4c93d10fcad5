//! The `optimize` operator: when the trigger starts an episode, it pauses the robot (or not, in
//! walking mode), asks the Bayesian optimiser (`nighthawk-bayesopt`) for settings, scores each
//! from the frames taken with it, and applies the best. The optimiser itself lives in
//! `libraries/bayesopt`.

mod optimize;

pub use optimize::{EpisodeDriver, EpisodeParams, MotionBlurParams};
