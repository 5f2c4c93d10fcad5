//! nighthawk-downsample against OpenCV 4.x `cv2.resize(..., interpolation=cv2.INTER_AREA)`,
//! recorded by `make_fixture.py` in `fixtures/inter_area.json`.
//!
//! Inputs are regenerated here from the fixture's seeds with the generator's rule. The fixture's
//! `gray`/`rgb` are OpenCV's float64 INTER_AREA rounded half away from zero, which is this crate's
//! contract: they must match exactly. OpenCV's 8-bit path (float32, halves to even) must be
//! within 1.

use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use serde_json::Value;

const FIXTURE: &str = include_str!("fixtures/inter_area.json");

/// Output `index` (0-based) of splitmix64 started at `seed`, as the generator's counter form.
fn splitmix64(seed: u64, index: u64) -> u64 {
    let mut z = seed.wrapping_add((index + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator's `pixels`: ramp plus the top bits of the sample's splitmix64 output, packed
/// without row padding (mono16 little-endian).
fn pixels(format: PixelFormat, seed: u64, width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(width * height * format.bytes_per_pixel());
    for y in 0..height {
        for x in 0..width {
            match format {
                PixelFormat::Mono16 => {
                    let ramp = (x * 49151 / (width - 1)) as u64;
                    let z = splitmix64(seed, (y * width + x) as u64);
                    out.extend_from_slice(&((ramp + (z >> 50)) as u16).to_le_bytes());
                }
                _ => {
                    let channels = if format == PixelFormat::Mono8 { 1 } else { 3 };
                    let ramps = [
                        x * 191 / (width - 1),
                        y * 191 / (height - 1),
                        (x + y) * 191 / (width + height - 2),
                    ];
                    for (c, ramp) in ramps.iter().enumerate().take(channels) {
                        let z = splitmix64(seed, ((y * width + x) * channels + c) as u64);
                        out.push((*ramp as u64 + (z >> 58)) as u8);
                    }
                }
            }
        }
    }
    out
}

fn base64(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {:?}", c as char),
    };
    let mut out = Vec::with_capacity(text.len() / 4 * 3);
    for chunk in text.as_bytes().chunks(4) {
        let data: Vec<u8> = chunk.iter().copied().filter(|&c| c != b'=').collect();
        let bits = data.iter().enumerate().fold(0u32, |acc, (i, &c)| {
            acc | u32::from(value(c)) << (18 - 6 * i)
        });
        out.extend_from_slice(&bits.to_be_bytes()[1..data.len()]);
    }
    out
}

struct Case<'a> {
    json: &'a Value,
    name: &'a str,
    format: PixelFormat,
    width: usize,
    height: usize,
    resizer: Resizer,
    out_len: usize,
    src: Vec<u8>,
}

fn cases(fixture: &Value) -> Vec<Case<'_>> {
    let size = |case: &Value, key: &str| case[key].as_u64().expect(key) as usize;
    fixture["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .map(|json| {
            let format = match json["format"].as_str().expect("format") {
                "mono8" => PixelFormat::Mono8,
                "mono16" => PixelFormat::Mono16,
                "rgb8" => PixelFormat::Rgb8,
                other => panic!("unknown format {other}"),
            };
            let (width, height) = (size(json, "width"), size(json, "height"));
            let (out_width, out_height) = (size(json, "out_width"), size(json, "out_height"));
            Case {
                json,
                name: json["name"].as_str().expect("name"),
                format,
                width,
                height,
                resizer: Resizer::new(width, height, out_width, out_height).unwrap(),
                out_len: out_width * out_height,
                src: pixels(format, json["seed"].as_u64().expect("seed"), width, height),
            }
        })
        .collect()
}

/// `(index, got, expected)` of each differing sample.
fn differences(got: &[u8], expected: &[u8]) -> Vec<(usize, u8, u8)> {
    assert_eq!(got.len(), expected.len());
    (0..got.len())
        .filter(|&i| got[i] != expected[i])
        .map(|i| (i, got[i], expected[i]))
        .collect()
}

fn bgr_of(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3)
        .flat_map(|p| [p[2], p[1], p[0]])
        .collect()
}

#[test]
fn gray_equals_opencv_float64_rounded_half_away() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let mut failures = Vec::new();
    for case in cases(&fixture) {
        let expected = base64(case.json["gray"].as_str().expect("gray"));
        let stride = case.width * case.format.bytes_per_pixel();
        let mut got = vec![0u8; case.out_len];
        case.resizer
            .gray(&case.src, stride, case.format, &mut got)
            .unwrap();
        let diffs = differences(&got, &expected);
        if !diffs.is_empty() {
            failures.push(format!(
                "{}: {} of {} differ, first {:?}",
                case.name,
                diffs.len(),
                got.len(),
                &diffs[..diffs.len().min(5)]
            ));
        }
        if case.format == PixelFormat::Rgb8 {
            let mut from_bgr = vec![0u8; case.out_len];
            case.resizer
                .gray(&bgr_of(&case.src), stride, PixelFormat::Bgr8, &mut from_bgr)
                .unwrap();
            assert_eq!(from_bgr, got, "{}: bgr8 and rgb8 disagree", case.name);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn rgb_equals_opencv_float64_rounded_half_away() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let mut checked = 0;
    for case in cases(&fixture) {
        let Some(expected) = case.json["rgb"].as_str() else {
            continue;
        };
        let expected = base64(expected);
        let stride = case.width * 3;
        let mut got = vec![0u8; case.out_len * 3];
        case.resizer
            .rgb(&case.src, stride, case.format, &mut got)
            .unwrap();
        let diffs = differences(&got, &expected);
        assert!(
            diffs.is_empty(),
            "{}: {} differ, first {:?}",
            case.name,
            diffs.len(),
            &diffs[..diffs.len().min(5)]
        );
        let mut from_bgr = vec![0u8; case.out_len * 3];
        case.resizer
            .rgb(&bgr_of(&case.src), stride, PixelFormat::Bgr8, &mut from_bgr)
            .unwrap();
        assert_eq!(from_bgr, got, "{}: bgr8 and rgb8 disagree", case.name);
        checked += 1;
    }
    assert!(checked >= 3);
}

#[test]
fn within_one_of_opencv_8bit() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let mut checked = 0;
    for case in cases(&fixture) {
        let Some(diffs) = case.json["opencv_8bit_diffs"].as_array() else {
            continue;
        };
        let rgb = case.json.get("rgb").is_some();
        let stride = case.width * case.format.bytes_per_pixel();
        let mut got = vec![0u8; case.out_len * if rgb { 3 } else { 1 }];
        if rgb {
            case.resizer.rgb(&case.src, stride, case.format, &mut got)
        } else {
            case.resizer.gray(&case.src, stride, case.format, &mut got)
        }
        .unwrap();
        let mut opencv = got.clone();
        for diff in diffs {
            let (i, v) = (
                diff[0].as_u64().unwrap() as usize,
                diff[1].as_u64().unwrap(),
            );
            opencv[i] = v as u8;
        }
        let worst = got
            .iter()
            .zip(&opencv)
            .map(|(&a, &b)| a.abs_diff(b))
            .max()
            .unwrap_or(0);
        assert!(
            worst <= 1,
            "{}: off by {worst} from OpenCV 8-bit",
            case.name
        );
        checked += 1;
    }
    assert!(checked >= 5);
}

#[test]
fn row_padding_changes_nothing() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    for case in cases(&fixture) {
        let row = case.width * case.format.bytes_per_pixel();
        // Odd padding, filled with 0xFF that would show in any output that read it.
        let stride = row + 7;
        let mut padded = vec![0xFFu8; (case.height - 1) * stride + row];
        for y in 0..case.height {
            padded[y * stride..][..row].copy_from_slice(&case.src[y * row..][..row]);
        }
        let mut compact_out = vec![0u8; case.out_len];
        let mut padded_out = vec![0u8; case.out_len];
        case.resizer
            .gray(&case.src, row, case.format, &mut compact_out)
            .unwrap();
        case.resizer
            .gray(&padded, stride, case.format, &mut padded_out)
            .unwrap();
        assert_eq!(compact_out, padded_out, "{}", case.name);
    }
}
