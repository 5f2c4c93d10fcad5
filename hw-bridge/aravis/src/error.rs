//! What can go wrong with a GenICam camera, each with what to do about it.

/// Errors of `capture/aravis`. Aravis's own message is kept as `reason`.
#[derive(Debug, thiserror::Error)]
pub enum AravisError {
    #[error(
        "no GenICam camera found; `arv-tool-0.8` lists cameras (a GigE camera must be on a subnet \
         of this machine, a USB3 one needs read/write access: aravis-tools' udev rules)"
    )]
    NoCamera,
    #[error(
        "GenICam camera `{0}` not found; `arv-tool-0.8` lists the cameras there are by id and \
         address, `arv-tool-0.8 -n ID control DeviceSerialNumber` shows a serial"
    )]
    NotFound(String),
    #[error("cannot open GenICam camera `{camera}`: {reason} (is another program, e.g. arv-viewer-0.8, holding it?)")]
    Open { camera: String, reason: String },
    #[error("{camera}: {feature}: {reason}")]
    Feature {
        camera: String,
        feature: String,
        reason: String,
    },
    #[error("{camera} has no {what} ({features}): {fix}")]
    Missing {
        camera: String,
        what: &'static str,
        features: &'static str,
        fix: &'static str,
    },
    #[error("{camera}: cannot start streaming: {reason}")]
    Stream { camera: String, reason: String },
}
