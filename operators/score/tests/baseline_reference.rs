//! The baseline metrics against `shared/reference/baseline_metrics.json`, values computed
//! independently of the project: every image case and every inline synthetic case, all four
//! metrics, relative 1e-6.

use std::path::{Path, PathBuf};

use nighthawk_score::baseline::{
    ewg, m_shim, m_softperc, mean_intensity_error, GrayImage, MetricError,
};
use serde_json::Value;

/// `shared/` sits beside the repository (here and in CI's fresh clone alike).
fn reference_dir() -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/reference"
    ))
    .to_path_buf()
}

fn reference() -> Value {
    let path = reference_dir().join("baseline_metrics.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const RELATIVE_TOLERANCE: f64 = 1e-6;

type Metric = fn(&GrayImage) -> Result<f64, MetricError>;

/// Each metric under its key in the reference.
const METRICS: [(&str, Metric); 4] = [
    ("mean_intensity_error", mean_intensity_error),
    ("m_shim", m_shim),
    ("m_softperc", m_softperc),
    ("ewg", ewg),
];

fn field<'a>(case: &'a Value, key: &str) -> &'a Value {
    case.get(key)
        .unwrap_or_else(|| panic!("case lacks {key:?}: {case}"))
}

fn as_usize(value: &Value) -> usize {
    value
        .as_u64()
        .unwrap_or_else(|| panic!("not a size: {value}")) as usize
}

/// Checks all four metrics of one case; returns a description of each mismatch.
fn check(name: &str, case: &Value, image: &GrayImage) -> Vec<String> {
    let mut failures = Vec::new();
    for (key, metric) in METRICS {
        let expected = field(case, key)
            .as_f64()
            .unwrap_or_else(|| panic!("{name}: {key} is not a number"));
        match metric(image) {
            Ok(got) => {
                let error = (got - expected).abs();
                if error > RELATIVE_TOLERANCE * expected.abs() {
                    failures.push(format!(
                        "{name} {key}: got {got:.17e}, expected {expected:.17e} \
                         (relative error {:.3e})",
                        error / expected.abs()
                    ));
                }
            }
            Err(e) => failures.push(format!("{name} {key}: {e}")),
        }
    }
    failures
}

#[test]
fn image_cases_match_the_reference() {
    let reference = reference();
    let cases = field(&reference, "cases")
        .as_array()
        .expect("cases is a list");
    assert!(!cases.is_empty());
    let mut failures = Vec::new();
    for case in cases {
        let name = field(case, "image").as_str().expect("image is a path");
        let path = reference_dir().join(name);
        let decoded = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The reference is defined on the stored 8-bit grey values: no colour conversion.
        let image::DynamicImage::ImageLuma8(grey) = decoded else {
            panic!("{} is not 8-bit grey", path.display());
        };
        let (width, height) = (grey.width() as usize, grey.height() as usize);
        assert_eq!(
            (width, height),
            (
                as_usize(field(case, "width")),
                as_usize(field(case, "height"))
            ),
            "{name}"
        );
        let image = GrayImage::new(width, height, width, grey.as_raw()).unwrap();
        failures.extend(check(name, case, &image));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn synthetic_cases_match_the_reference() {
    let reference = reference();
    let cases = field(&reference, "synthetic_cases")
        .as_array()
        .expect("synthetic_cases is a list");
    assert!(!cases.is_empty());
    let mut failures = Vec::new();
    for case in cases {
        let name = field(case, "name").as_str().expect("name is a string");
        let width = as_usize(field(case, "width"));
        let height = as_usize(field(case, "height"));
        let rows = field(case, "pixels").as_array().expect("pixels is a list");
        assert_eq!(rows.len(), height, "{name}");
        let mut pixels = Vec::with_capacity(width * height);
        for row in rows {
            let row = row.as_array().expect("a row is a list");
            assert_eq!(row.len(), width, "{name}");
            pixels.extend(row.iter().map(|v| {
                u8::try_from(as_usize(v)).unwrap_or_else(|_| panic!("{name}: {v} is not 8-bit"))
            }));
        }
        let image = GrayImage::new(width, height, width, &pixels).unwrap();
        failures.extend(check(name, case, &image));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
