//! The GenICam camera driver (GigE Vision and USB3 Vision, such as the FLIR Blackfly S of the
//! paper's rig), through Aravis (Debian's libaravis 0.8). Its operator, `capture/aravis`, is
//! `operators/capture/src/aravis.rs`.
//!
//! Exposure goes through `ExposureTime` or `ExposureTimeAbs`, whichever the camera has
//! ([`features`]); every frame carries the exposure the camera reports (from chunk data where
//! the camera sends it, else the feature's value). A camera that disappears is reopened with
//! back-off on a thread of its own ([`reconnect`]) while the graph keeps running.
//!
//! Tested against Aravis's fake GigE Vision camera (`arv-fake-gv-camera-0.8`), which has
//! `ExposureTimeAbs`, `AcquisitionFrameRate`, binning, a region and Mono8/BayerRG8, but no
//! `ExposureAuto`, no dB gain and no chunk data: those paths need a real camera.

pub mod camera;
pub mod error;
pub mod features;
pub mod frame;
mod newer;
pub mod reconnect;

pub use camera::Roi;
pub use error::AravisError;
