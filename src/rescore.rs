//! `nighthawk experiment recording`: a recorded mission re-scored with every objective, so the
//! objective question (M_feat, keypoints, guarded, the classic metrics) can be settled on footage
//! from the field: which frames each objective prefers, and how far the objectives agree.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context as _, Result};

use crate::score_cmd::{each_score, ScoreArgs};

/// Columns of scores.csv: the frame's setting, then every objective.
const SETTING: [&str; 3] = ["exposure_us", "gain_db", "led_power"];
const OBJECTIVES: [&str; 10] = [
    "m_feat",
    "keypoints",
    "guarded",
    "snr",
    "mean_repeatability",
    "mean_reliability",
    "mean_intensity",
    "m_shim",
    "m_softperc",
    "ewg",
];

/// Ranks, ties sharing their mean rank.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman's rank correlation; NaN when either side is constant.
pub(crate) fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

pub fn rescore(recording: &Path, model: &str, size: (usize, usize), out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let args = ScoreArgs {
        images: vec![recording.to_path_buf()],
        metric: Vec::new(),
        model: model.to_owned(),
        size: Some(format!("{}x{}", size.0, size.1)),
        threads: 2,
        json: true,
    };
    let mut rows = Vec::new();
    eprintln!("re-scoring {} with every objective", recording.display());
    each_score(&args, |json, _| {
        rows.push(json);
        Ok(())
    })?;
    if rows.len() < 2 {
        bail!(
            "{} has {} frame(s): at least 2 are needed to compare objectives",
            recording.display(),
            rows.len()
        );
    }
    let number = |row: &serde_json::Map<String, serde_json::Value>, key: &str| {
        row.get(key)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    let mut csv = format!("frame,{},{}\n", SETTING.join(","), OBJECTIVES.join(","));
    for (index, row) in rows.iter().enumerate() {
        let fields: Vec<String> = SETTING
            .iter()
            .chain(&OBJECTIVES)
            .map(|key| number(row, key).to_string())
            .collect();
        let _ = writeln!(csv, "{index},{}", fields.join(","));
    }
    let csv_path = out.join("scores.csv");
    std::fs::write(&csv_path, csv)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;

    let columns: Vec<Vec<f64>> = OBJECTIVES
        .iter()
        .map(|key| rows.iter().map(|row| number(row, key)).collect())
        .collect();
    let mut report = format!(
        "# {} re-scored with every objective\n\n{} frames at {}x{}, R2D2 model `{model}`; every frame in `scores.csv`.\n\n",
        recording.display(),
        rows.len(),
        size.0,
        size.1
    );
    report.push_str("| objective | mean | best frame | its exposure (µs) | its LED power |\n|---|---|---|---|---|\n");
    for (key, values) in OBJECTIVES.iter().zip(&columns) {
        let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let best = (0..values.len())
            .filter(|&i| values[i].is_finite())
            .max_by(|&a, &b| values[a].total_cmp(&values[b]));
        let (frame, exposure, led) = best.map_or(("–".to_owned(), f64::NAN, f64::NAN), |i| {
            (
                i.to_string(),
                number(&rows[i], "exposure_us"),
                number(&rows[i], "led_power"),
            )
        });
        let _ = writeln!(
            report,
            "| {key} | {mean:.4} | {frame} | {exposure:.0} | {led:.3} |"
        );
    }
    report.push_str("\nSpearman rank correlation between objectives over the frames (1: they order the frames alike):\n\n");
    let _ = writeln!(report, "| | {} |", OBJECTIVES.join(" | "));
    let _ = writeln!(report, "|---|{}", "---|".repeat(OBJECTIVES.len()));
    for (key, a) in OBJECTIVES.iter().zip(&columns) {
        let cells: Vec<String> = columns
            .iter()
            .map(|b| {
                let pairs: (Vec<f64>, Vec<f64>) = a
                    .iter()
                    .zip(b)
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .map(|(x, y)| (*x, *y))
                    .unzip();
                format!("{:.2}", spearman(&pairs.0, &pairs.1))
            })
            .collect();
        let _ = writeln!(report, "| {key} | {} |", cells.join(" | "));
    }
    let report_path = out.join("report.md");
    std::fs::write(&report_path, report)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    eprintln!("report: {}", report_path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_is_one_for_the_same_order_and_minus_one_reversed() {
        let a = [1.0, 5.0, 2.0, 9.0];
        assert!((spearman(&a, &[10.0, 50.0, 20.0, 90.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[4.0, 2.0, 3.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0]), vec![1.5, 0.0, 1.5]);
        assert!(spearman(&a, &[1.0; 4]).is_nan());
    }
}
