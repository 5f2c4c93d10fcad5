//! The V4L2 camera driver (UVC webcams and other V4L2 cameras); its operator, `capture/v4l2`, is
//! `operators/capture/src/v4l2.rs`. The V4L2 calls are
//! raw ioctls on hand-written ABI structs ([`sys`]) rather than the `v4l` crate, whose bindgen
//! build needs libclang, a system package the project's set-up cannot install.
//!
//! The parts that need no camera — the control mapping ([`controls`]), the pixel conversion
//! ([`convert`]), the ABI layout and the errors for a missing or wrong device — are tested here;
//! streaming itself needs a real camera (see the README).

pub mod controls;
pub mod convert;
pub mod device;
pub mod sys;

pub use device::{Device, V4l2Error};
