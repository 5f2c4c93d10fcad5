//! An image-utility landscape tabulated on a grid (recorded from the simulator), interpolated
//! bilinearly: a realistic benchmark objective that needs no camera.

use serde::Deserialize;

use crate::error::Error;
use crate::space::{Bounds, Point};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LandscapeFile {
    led_power: Vec<f64>,
    exposure_us: Vec<f64>,
    /// Row-major: `value[i][j]` is the utility at `led_power[i]`, `exposure_us[j]`.
    value: Vec<Vec<f64>>,
}

/// Utility on a led_power × exposure_us grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GridLandscape {
    led_power: Vec<f64>,
    exposure_us: Vec<f64>,
    /// Row-major over led_power × exposure_us.
    values: Vec<f64>,
}

fn strictly_increasing(axis: &[f64]) -> bool {
    axis.len() >= 2 && axis.iter().all(|v| v.is_finite()) && axis.windows(2).all(|w| w[0] < w[1])
}

impl GridLandscape {
    /// Parses `{"led_power": [..], "exposure_us": [..], "value": [[..], ..]}`.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        let file: LandscapeFile = serde_json::from_str(text).map_err(Error::LandscapeJson)?;
        if !strictly_increasing(&file.led_power) {
            return Err(Error::InvalidLandscape(
                "led_power needs at least two finite, strictly increasing values",
            ));
        }
        if !strictly_increasing(&file.exposure_us) {
            return Err(Error::InvalidLandscape(
                "exposure_us needs at least two finite, strictly increasing values",
            ));
        }
        if file.value.len() != file.led_power.len()
            || file
                .value
                .iter()
                .any(|row| row.len() != file.exposure_us.len())
        {
            return Err(Error::InvalidLandscape(
                "value must have one row per led_power entry and one column per exposure_us entry",
            ));
        }
        let values: Vec<f64> = file.value.into_iter().flatten().collect();
        if !values.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidLandscape("values must be finite"));
        }
        Ok(Self {
            led_power: file.led_power,
            exposure_us: file.exposure_us,
            values,
        })
    }

    pub fn led_power_range(&self) -> Bounds {
        Bounds::new(self.led_power[0], self.led_power[self.led_power.len() - 1])
    }

    pub fn exposure_range(&self) -> Bounds {
        Bounds::new(
            self.exposure_us[0],
            self.exposure_us[self.exposure_us.len() - 1],
        )
    }

    /// Bilinear interpolation; points outside the grid take the value at its edge.
    pub fn value(&self, led_power: f64, exposure_us: f64) -> f64 {
        let (i, s) = locate(&self.led_power, led_power);
        let (j, t) = locate(&self.exposure_us, exposure_us);
        let cols = self.exposure_us.len();
        let at = |a: usize, b: usize| self.values[a * cols + b];
        (1.0 - s) * ((1.0 - t) * at(i, j) + t * at(i, j + 1))
            + s * ((1.0 - t) * at(i + 1, j) + t * at(i + 1, j + 1))
    }

    /// The largest grid value and where it is; bilinear interpolation never exceeds it.
    pub fn maximum(&self) -> (Point, f64) {
        let (index, value) =
            self.values
                .iter()
                .enumerate()
                .fold((0, f64::NEG_INFINITY), |best, (k, &v)| {
                    if v > best.1 {
                        (k, v)
                    } else {
                        best
                    }
                });
        let cols = self.exposure_us.len();
        let point = Point {
            led_power: self.led_power[index / cols],
            exposure_us: self.exposure_us[index % cols],
            gain_db: None,
        };
        (point, value)
    }

    pub fn minimum_value(&self) -> f64 {
        self.values.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// Cell index and fractional position of `x` on `axis`, clamped to the grid.
fn locate(axis: &[f64], x: f64) -> (usize, f64) {
    let last = axis.len() - 2;
    let cell = axis
        .partition_point(|&a| a <= x)
        .saturating_sub(1)
        .min(last);
    let fraction = ((x - axis[cell]) / (axis[cell + 1] - axis[cell])).clamp(0.0, 1.0);
    (cell, fraction)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_bilinearly_and_validates() {
        let json = r#"{"led_power": [0, 0.5, 1], "exposure_us": [100, 1000],
                        "value": [[0, 1], [2, 3], [4, 9]]}"#;
        let grid = GridLandscape::from_json(json).unwrap();
        assert_eq!(grid.value(0.0, 100.0), 0.0);
        assert_eq!(grid.value(1.0, 1000.0), 9.0);
        // Centre of the first cell: mean of its corners.
        assert!((grid.value(0.25, 550.0) - 1.5).abs() < 1e-12);
        // Along an edge, linear in exposure_us.
        assert!((grid.value(0.5, 325.0) - 2.25).abs() < 1e-12);
        // Outside the grid: clamped.
        assert_eq!(grid.value(2.0, 5000.0), 9.0);
        let (at, max) = grid.maximum();
        assert_eq!((at.led_power, at.exposure_us, max), (1.0, 1000.0, 9.0));
        assert_eq!(grid.minimum_value(), 0.0);
        assert_eq!(grid.exposure_range(), Bounds::new(100.0, 1000.0));

        for bad in [
            r#"{"led_power": [0, 1], "exposure_us": [100, 1000], "value": [[0, 1]]}"#,
            r#"{"led_power": [1, 0], "exposure_us": [100, 1000], "value": [[0, 1], [0, 1]]}"#,
            r#"{"led_power": [0, 1], "exposure_us": [100, 1000], "value": [[0, 1], [0, 1]], "x": 1}"#,
            "not json",
        ] {
            assert!(GridLandscape::from_json(bad).is_err(), "{bad}");
        }
    }

    /// The benchmark skips a landscape it cannot read with a note; this makes a broken or
    /// re-gridded fixture fail instead.
    #[test]
    fn every_recorded_landscape_parses_on_the_fixture_grid() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
        let read = |path: &str| {
            let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
            GridLandscape::from_json(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
        };
        let fixture = read(&format!("{root}/utility_landscape.json"));
        let mut held_out = 0;
        for entry in std::fs::read_dir(format!("{root}/held-out")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().and_then(|e| e.to_str()) != Some("json") {
                continue;
            }
            let grid = read(path.to_str().unwrap());
            assert_eq!(grid.led_power, fixture.led_power, "{path:?}");
            assert_eq!(grid.exposure_us, fixture.exposure_us, "{path:?}");
            // M_feat = repeatability · reliability², each a mean of probabilities.
            let (_, max) = grid.maximum();
            assert!(max > 0.0 && max < 1.0, "{path:?}: maximum {max}");
            held_out += 1;
        }
        assert_eq!(
            held_out, 27,
            "held-out landscapes (see fixtures/held-out/README.md)"
        );
    }
}
