//! Frame resizing and pixel-format conversion for scorers, and the `downsample` operator.

mod operator;
pub mod resize;

pub use operator::{Downsample, DownsampleParams};
