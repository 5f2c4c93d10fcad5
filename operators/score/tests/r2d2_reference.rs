//! R2D2 through ONNX Runtime against values computed independently of the project.

use std::path::{Path, PathBuf};

use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{Objective, R2d2, R2d2Config};

fn reference_dir() -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/reference"
    ))
    .to_path_buf()
}

#[test]
fn every_reference_case_agrees_within_1e4() {
    let text = std::fs::read_to_string(reference_dir().join("r2d2_expected.json"))
        .expect("r2d2_expected.json");
    let expected: serde_json::Value = serde_json::from_str(&text).expect("json");
    let cases = expected["cases"].as_array().expect("cases");
    assert!(cases.len() >= 32);
    let tolerance = 1e-4;
    for (model, key) in [
        ("r2d2", "r2d2_WASF_N16"),
        ("faster2d2", "faster2d2_WASF_N16"),
    ] {
        let mut scorer = R2d2::new(&R2d2Config {
            objective: Objective::Mfeat,
            model: model.to_owned(),
            threads: 2,
            ..R2d2Config::default()
        })
        .expect("model loads (run tools/setup for ONNX Runtime)");
        for case in cases {
            let file = case["image"].as_str().expect("image");
            let grey = image::open(reference_dir().join(file))
                .expect("png")
                .into_luma8();
            let (width, height) = (grey.width() as usize, grey.height() as usize);
            let image = GrayImage::new(width, height, width, grey.as_raw()).expect("image");
            let (utility, shape) = scorer
                .infer(&image, |maps| (maps.m_feat(), (maps.height, maps.width)))
                .expect("inference");
            let want = &case[key];
            let check = |name: &str, got: f64| {
                let wanted = want[name].as_f64().expect("number");
                assert!(
                    (got - wanted).abs() <= tolerance,
                    "{model} {file} {name}: {got} vs {wanted}"
                );
            };
            check("mean_repeatability", utility.mean_repeatability);
            check("mean_reliability", utility.mean_reliability);
            check("m_feat", utility.value);
            let shape_wanted = &want["output_shape"];
            assert_eq!(
                (shape.0 as u64, shape.1 as u64),
                (
                    shape_wanted[2].as_u64().expect("h"),
                    shape_wanted[3].as_u64().expect("w")
                ),
                "{model} {file}"
            );
        }
    }
}

#[test]
fn a_missing_model_names_the_paths_and_the_export_command() {
    let error = R2d2::new(&R2d2Config {
        model: "/nonexistent/model.onnx".to_owned(),
        ..R2d2Config::default()
    })
    .err()
    .expect("missing model rejected");
    let message = error.to_string();
    assert!(message.contains("/nonexistent/model.onnx"), "{message}");
    assert!(message.contains("export-r2d2"), "{message}");
}

#[test]
fn a_corrupt_model_is_rejected_with_its_path() {
    let dir = tempfile_dir();
    let path = dir.join("corrupt.onnx");
    std::fs::write(&path, b"not an onnx file").expect("write");
    let error = R2d2::new(&R2d2Config {
        model: path.display().to_string(),
        ..R2d2Config::default()
    })
    .err()
    .expect("corrupt model rejected");
    assert!(error.to_string().contains("corrupt.onnx"), "{error}");
}

#[test]
fn a_frame_below_the_receptive_field_is_a_clear_error() {
    let mut scorer = R2d2::new(&R2d2Config::default()).expect("model loads");
    let pixels = vec![128u8; 8 * 8];
    let image = GrayImage::new(8, 8, 8, &pixels).expect("image");
    let error = scorer
        .infer(&image, |maps| maps.m_feat())
        .expect_err("rejected");
    assert!(error.to_string().contains("receptive field"), "{error}");
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nighthawk-score-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn the_int8_model_ranks_the_reference_images_like_fp32() {
    let text = std::fs::read_to_string(reference_dir().join("r2d2_expected.json")).expect("json");
    let expected: serde_json::Value = serde_json::from_str(&text).expect("json");
    let mut int8 = R2d2::new(&R2d2Config {
        objective: Objective::Mfeat,
        model: "faster2d2-int8".to_owned(),
        ..R2d2Config::default()
    })
    .expect("int8 model loads");
    let (mut fp32_values, mut int8_values) = (Vec::new(), Vec::new());
    for case in expected["cases"].as_array().expect("cases") {
        if case["width"] != 160 {
            continue;
        }
        let grey = image::open(reference_dir().join(case["image"].as_str().expect("image")))
            .expect("png")
            .into_luma8();
        let image = GrayImage::new(160, 120, 160, grey.as_raw()).expect("image");
        int8_values.push(
            int8.infer(&image, |maps| maps.m_feat().value)
                .expect("inference"),
        );
        fp32_values.push(
            case["faster2d2_WASF_N16"]["m_feat"]
                .as_f64()
                .expect("m_feat"),
        );
    }
    let rank = |values: &[f64]| -> Vec<f64> {
        let mut order: Vec<usize> = (0..values.len()).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        let mut ranks = vec![0.0; values.len()];
        for (rank, index) in order.into_iter().enumerate() {
            ranks[index] = rank as f64;
        }
        ranks
    };
    let (a, b) = (rank(&fp32_values), rank(&int8_values));
    let n = a.len() as f64;
    let d2: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
    let rho = 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
    // This CPU's own int8 kernels; the AVX2-without-VNNI ones are tested under valgrind by
    // tools/quantize-r2d2/test_int8.py.
    assert!(
        rho >= 0.98,
        "Spearman {rho} between int8 and fp32 on {n} reference images with int8 kernel {}",
        nighthawk_score::int8_check::int8_kernel().unwrap_or("not x86")
    );
}
