//! What NightHawk's hardware camera operators (`capture/v4l2`, `capture/aravis`, in
//! `operators/capture/`) share, so that each exists once: the LED-power timeline each frame is
//! stamped from ([`LedTimeline`]) and the Bayer demosaicing of colour sensors ([`debayer`]).

pub mod debayer;
mod led;

pub use led::LedTimeline;
