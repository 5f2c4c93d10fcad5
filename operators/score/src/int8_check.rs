//! The load-time check of an INT8 model: ONNX Runtime's int8 kernels differ per CPU (on x86
//! without VNNI, U8S8 products go through VPMADDUBSW, whose 16-bit sums saturate), so a model
//! that ranks frames like fp32 on one machine can rank them at random on the next. Before an
//! INT8 model scores anything, it scores the built-in check frames on the session's own
//! kernels and must land within the tolerance of the fp32 values `tools/quantize-r2d2` recorded
//! in the model's metadata.

use std::path::Path;

use serde::Deserialize;

use crate::baseline::GrayImage;
use crate::ScoreError;

/// The model metadata key that `tools/quantize-r2d2/quantize.py --keep` writes.
pub const CHECK_KEY: &str = "nighthawk.int8_check";

/// Real textures at the scoring size (CC0 scenes from scikit-image's data, as in
/// `shared/reference`), normal, darkened and overexposed, in the order of their names: the order
/// the quantiser records their fp32 values in.
const CHECK_FRAMES: [(&str, &[u8]); 4] = [
    (
        "brick_over8.pgm",
        include_bytes!("int8_check/brick_over8.pgm"),
    ),
    ("camera.pgm", include_bytes!("int8_check/camera.pgm")),
    (
        "grass_dark0.1.pgm",
        include_bytes!("int8_check/grass_dark0.1.pgm"),
    ),
    ("gravel.pgm", include_bytes!("int8_check/gravel.pgm")),
];

/// What the quantiser recorded: the check frames' names and fp32 M_feat, and the tolerance.
#[derive(Debug, Deserialize)]
pub struct Int8Check {
    pub format: String,
    pub frames: Vec<String>,
    pub fp32_m_feat: Vec<f64>,
    pub max_relative_error: f64,
}

/// A check frame the model missed.
#[derive(Debug, Clone, PartialEq)]
pub struct Miss {
    pub frame: String,
    pub m_feat: f64,
    pub fp32_m_feat: f64,
}

impl Miss {
    pub fn relative_error(&self) -> f64 {
        (self.m_feat - self.fp32_m_feat).abs() / self.fp32_m_feat.abs()
    }
}

/// A binary PGM (P5, 8-bit) as (width, height, pixels).
fn decode_pgm(bytes: &[u8]) -> Option<(usize, usize, &[u8])> {
    let mut fields = Vec::with_capacity(4);
    let mut at = 0;
    while fields.len() < 4 {
        while bytes.get(at)?.is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while !bytes.get(at)?.is_ascii_whitespace() {
            at += 1;
        }
        fields.push(std::str::from_utf8(&bytes[start..at]).ok()?);
    }
    // One whitespace byte separates the header from the pixels.
    let pixels = bytes.get(at + 1..)?;
    let (width, height, max): (usize, usize, usize) = (
        fields[1].parse().ok()?,
        fields[2].parse().ok()?,
        fields[3].parse().ok()?,
    );
    (fields[0] == "P5" && max == 255 && pixels.len() == width * height)
        .then_some((width, height, pixels))
}

impl Int8Check {
    pub fn parse(path: &Path, text: &str) -> Result<Int8Check, ScoreError> {
        let invalid = |reason: String| ScoreError::ModelInvalid {
            path: path.to_path_buf(),
            reason,
        };
        let check: Int8Check = serde_json::from_str(text).map_err(|error| {
            invalid(format!("its `{CHECK_KEY}` metadata is unreadable: {error}"))
        })?;
        let tolerance_ok =
            check.max_relative_error.is_finite() && (0.0..1.0).contains(&check.max_relative_error);
        if check.frames.is_empty()
            || check.frames.len() != check.fp32_m_feat.len()
            || !tolerance_ok
            || check
                .fp32_m_feat
                .iter()
                .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err(invalid(format!(
                "its `{CHECK_KEY}` metadata needs as many positive fp32 values as frames and a tolerance in [0, 1)"
            )));
        }
        if let Some(unknown) = check
            .frames
            .iter()
            .find(|name| !CHECK_FRAMES.iter().any(|(known, _)| known == name))
        {
            return Err(invalid(format!(
                "its check frame `{unknown}` is not built into this binary; re-quantise with tools/quantize-r2d2/quantize.py --keep"
            )));
        }
        Ok(check)
    }

    /// Scores every recorded check frame with `m_feat` and returns those off by more than the
    /// tolerance.
    pub fn misses(
        &self,
        mut m_feat: impl FnMut(&GrayImage<'_>) -> Result<f64, ScoreError>,
    ) -> Result<Vec<Miss>, ScoreError> {
        let mut misses = Vec::new();
        for (name, &fp32_m_feat) in self.frames.iter().zip(&self.fp32_m_feat) {
            let Some((_, bytes)) = CHECK_FRAMES.iter().find(|(known, _)| known == name) else {
                continue; // `parse` refused unknown names.
            };
            let (width, height, pixels) = decode_pgm(bytes).ok_or_else(|| {
                ScoreError::Inference(format!("built-in check frame {name} is not an 8-bit PGM"))
            })?;
            let image = GrayImage::new(width, height, width, pixels)?;
            let miss = Miss {
                frame: name.clone(),
                m_feat: m_feat(&image)?,
                fp32_m_feat,
            };
            // A NaN error is a miss too.
            let within = miss.relative_error() <= self.max_relative_error;
            if !within {
                misses.push(miss);
            }
        }
        Ok(misses)
    }
}

/// The CPU's model name, for error messages and benchmark tables.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|line| line.starts_with("model name") || line.starts_with("Model"))
                .and_then(|line| line.split_once(':'))
                .map(|(_, name)| name.trim().to_owned())
        })
        .unwrap_or_else(|| format!("unknown {} CPU", std::env::consts::ARCH))
}

/// The CPU features ONNX Runtime's int8 kernels are chosen by, as present (`+`) or absent (`-`).
pub fn int8_features() -> String {
    features()
        .iter()
        .map(|(name, present)| format!("{}{name}", if *present { '+' } else { '-' }))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(target_arch = "x86_64")]
fn features() -> Vec<(&'static str, bool)> {
    use std::arch::is_x86_feature_detected as has;
    vec![
        ("avx2", has!("avx2")),
        ("fma", has!("fma")),
        ("avx512bw", has!("avx512bw")),
        ("avx512vnni", has!("avx512vnni")),
        ("avxvnni", has!("avxvnni")),
        ("amx-int8", amx_int8()),
    ]
}

/// AMX-INT8 as MLAS sees it: the CPUID bit (std's detection of it is not stable yet), and the
/// kernel's flag, which Linux shows only when it lets processes use the tile state. CPUID, not
/// /proc/cpuinfo alone, because an emulated CPU (valgrind) reports other features than the host.
#[cfg(target_arch = "x86_64")]
fn amx_int8() -> bool {
    // SAFETY: CPUID leaf 7 exists on every x86_64 CPU with AVX2, checked first.
    #[allow(unused_unsafe)]
    let leaf7 = std::arch::is_x86_feature_detected!("avx2")
        .then(|| unsafe { std::arch::x86_64::__cpuid_count(7, 0) });
    let cpuid = leaf7.is_some_and(|leaf| leaf.edx & (1 << 25) != 0);
    let kernel = std::fs::read_to_string("/proc/cpuinfo").is_ok_and(|text| {
        text.lines()
            .find(|line| line.starts_with("flags"))
            .is_some_and(|line| line.split_whitespace().any(|flag| flag == "amx_int8"))
    });
    cpuid && kernel
}

#[cfg(target_arch = "aarch64")]
fn features() -> Vec<(&'static str, bool)> {
    use std::arch::is_aarch64_feature_detected as has;
    vec![
        ("neon", has!("neon")),
        ("dotprod", has!("dotprod")),
        ("i8mm", has!("i8mm")),
    ]
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn features() -> Vec<(&'static str, bool)> {
    Vec::new()
}

/// Which of ONNX Runtime's (MLAS's) x86 U8S8 matrix kernels this CPU gets, inferred from CPUID
/// the way MLAS dispatches (ONNX Runtime does not report it); `None` off x86.
pub fn int8_kernel() -> Option<&'static str> {
    let features = features();
    let has = |name: &str| features.iter().any(|(n, present)| *n == name && *present);
    if !cfg!(target_arch = "x86_64") {
        return None;
    }
    Some(if has("amx-int8") {
        "AMX (no saturation)"
    } else if has("avx512vnni") {
        "AVX512-VNNI (no saturation)"
    } else if has("avxvnni") {
        "AVX-VNNI (no saturation)"
    } else if has("avx512bw") {
        "AVX-512BW VPMADDUBSW (U8S8 sums can saturate)"
    } else if has("avx2") {
        "AVX2 VPMADDUBSW (U8S8 sums can saturate)"
    } else {
        "SSE4.1"
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(values: &[f64], tolerance: f64) -> Int8Check {
        Int8Check {
            format: "u8u8".to_owned(),
            frames: CHECK_FRAMES[..values.len()]
                .iter()
                .map(|(name, _)| (*name).to_owned())
                .collect(),
            fp32_m_feat: values.to_vec(),
            max_relative_error: tolerance,
        }
    }

    #[test]
    fn every_built_in_frame_decodes_at_the_scoring_size() {
        for (name, bytes) in CHECK_FRAMES {
            let (width, height, pixels) = decode_pgm(bytes).expect(name);
            assert_eq!(
                (width, height, pixels.len()),
                (160, 120, 160 * 120),
                "{name}"
            );
        }
        assert_eq!(decode_pgm(b"P5 2 1 255\n\x01"), None, "short pixels");
        assert_eq!(decode_pgm(b"P2 1 1 255\n\x01"), None, "ASCII PGM");
    }

    #[test]
    fn frames_within_the_tolerance_pass_and_the_others_are_named() {
        let recorded = check(&[0.20, 0.30], 0.05);
        let mut calls = 0;
        let misses = recorded
            .misses(|_| {
                calls += 1;
                Ok(if calls == 1 { 0.205 } else { 0.36 })
            })
            .expect("scored");
        assert_eq!(calls, 2);
        assert_eq!(misses.len(), 1);
        assert_eq!(misses[0].frame, CHECK_FRAMES[1].0);
        assert!((misses[0].relative_error() - 0.2).abs() < 1e-12);
        let nan = recorded.misses(|_| Ok(f64::NAN)).expect("scored");
        assert_eq!(nan.len(), 2, "NaN scores are misses");
    }

    #[test]
    fn metadata_that_cannot_check_anything_is_refused() {
        let path = Path::new("m.onnx");
        let good = r#"{"format":"u8u8","frames":["camera.pgm"],"fp32_m_feat":[0.26],"max_relative_error":0.05}"#;
        assert!(Int8Check::parse(path, good).is_ok());
        for bad in [
            "not json",
            r#"{"format":"u8u8","frames":[],"fp32_m_feat":[],"max_relative_error":0.05}"#,
            r#"{"format":"u8u8","frames":["camera.pgm"],"fp32_m_feat":[0.26, 0.3],"max_relative_error":0.05}"#,
            r#"{"format":"u8u8","frames":["camera.pgm"],"fp32_m_feat":[0.26],"max_relative_error":7}"#,
            r#"{"format":"u8u8","frames":["elsewhere.pgm"],"fp32_m_feat":[0.26],"max_relative_error":0.05}"#,
        ] {
            let error = Int8Check::parse(path, bad).expect_err(bad).to_string();
            assert!(error.contains("m.onnx"), "{error}");
        }
    }

    #[test]
    fn the_features_name_the_kernel_deciding_flags() {
        let features = int8_features();
        if cfg!(target_arch = "x86_64") {
            assert!(
                features.contains("avx2") && features.contains("avx512vnni"),
                "{features}"
            );
            assert!(int8_kernel().is_some());
        }
    }
}
