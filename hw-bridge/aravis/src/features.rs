//! Which GenICam feature names a camera is driven through. Cameras differ: the SFNC names
//! (`ExposureTime`, `Gain`, in µs and dB) came with GenICam 2; older GigE Vision cameras carry
//! `ExposureTimeAbs` and `GainAbs` instead. The first name a camera has wins.

/// Exposure in µs: SFNC first (the Blackfly S), then the older GigE name (the fake camera).
pub const EXPOSURE: &[&str] = &["ExposureTime", "ExposureTimeAbs"];
/// Gain in dB. `GainRaw` is not in the list: its unit is the vendor's, not dB.
pub const GAIN: &[&str] = &["Gain", "GainAbs"];
/// The camera's own exposure control, `Continuous` or `Off`.
pub const EXPOSURE_AUTO: &str = "ExposureAuto";
/// The camera's own gain control: off before the gain is written, or the write is refused.
pub const GAIN_AUTO: &str = "GainAuto";
/// Chunk data: the exposure each frame was actually taken with, carried in the frame itself.
pub const CHUNK_MODE: &str = "ChunkModeActive";
pub const CHUNK_SELECTOR: &str = "ChunkSelector";
pub const CHUNK_EXPOSURE_ENTRY: &str = "ExposureTime";
pub const CHUNK_EXPOSURE: &str = "ChunkExposureTime";

/// The first of `candidates` the camera has.
pub fn first_available(
    candidates: &'static [&'static str],
    available: impl Fn(&str) -> bool,
) -> Option<&'static str> {
    candidates.iter().copied().find(|name| available(name))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera_with(features: &'static [&'static str]) -> impl Fn(&str) -> bool {
        move |name| features.contains(&name)
    }

    #[test]
    fn exposure_goes_through_exposure_time_where_the_camera_has_it_else_the_abs_name() {
        let blackfly = camera_with(&["ExposureTime", "ExposureAuto", "Gain"]);
        assert_eq!(first_available(EXPOSURE, &blackfly), Some("ExposureTime"));
        // Some cameras carry both; the SFNC name is the one in µs on every camera.
        let both = camera_with(&["ExposureTimeAbs", "ExposureTime"]);
        assert_eq!(first_available(EXPOSURE, both), Some("ExposureTime"));
        let fake = camera_with(&["ExposureTimeAbs", "GainRaw"]);
        assert_eq!(first_available(EXPOSURE, &fake), Some("ExposureTimeAbs"));
        assert_eq!(first_available(EXPOSURE, camera_with(&["Width"])), None);
    }

    #[test]
    fn gain_in_db_only_through_gain_or_gain_abs_never_the_vendor_unit_raw_value() {
        assert_eq!(first_available(GAIN, camera_with(&["Gain"])), Some("Gain"));
        assert_eq!(
            first_available(GAIN, camera_with(&["GainRaw", "GainAbs"])),
            Some("GainAbs")
        );
        assert_eq!(first_available(GAIN, camera_with(&["GainRaw"])), None);
    }
}
