//! Frame resizing and pixel-format conversion for scorers, and the `downsample` operator.

mod downsample;
pub mod resize;

pub use downsample::{Downsample, DownsampleParams};
