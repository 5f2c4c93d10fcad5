//! The `optimize` family. `optimize`: when the trigger starts an episode, it pauses the robot (or
//! not, in walking mode), asks the Bayesian optimiser (`nighthawk-bayesopt`) for settings, scores
//! each from the frames taken with it, and applies the best. `optimize/single-shot`: never
//! pauses; it optimises over virtual exposures of the latest frame (`nighthawk-relight`) and
//! holds the chosen brightness in between. The optimiser itself lives in `libraries/bayesopt`.

mod fast_loop;
mod lagged_noise;
mod optimize;
mod single_shot;
mod virtual_search;

pub use optimize::{EpisodeDriver, EpisodeParams, MotionBlurParams};
pub use single_shot::{SingleShot, SingleShotParams};
pub use virtual_search::{Choice, Decision, Job, Search};
