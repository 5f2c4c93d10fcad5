//! `report/console`: a live one-line status of the mission on stderr and a summary when the graph
//! stops (optionally also as JSON), so `nighthawk run` tells an operator what happened.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use nighthawk_messages::{MessageKind, OptimizerState, OptimizerStatus, Score};
use nighthawk_runtime::{expect_message, Context, Event, Operator, OperatorError, PortDecl};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ConsoleParams {
    /// Redraw the status line at most this often, milliseconds (0: no live line).
    pub refresh_ms: u64,
    /// Also write the summary as JSON to this file.
    pub summary_json: Option<PathBuf>,
    /// Frame rate of the camera, to turn frames into seconds in the summary.
    pub fps: f64,
    /// Also log every score as CSV here: frame_seq, value, mean_repeatability,
    /// mean_reliability, state (the optimiser's when the score arrived), episode, and the
    /// exposure_us, gain_db, led_power the frame was taken with.
    pub scores_csv: Option<PathBuf>,
}

impl Default for ConsoleParams {
    fn default() -> Self {
        Self {
            refresh_ms: 250,
            summary_json: None,
            fps: 30.0,
            scores_csv: None,
        }
    }
}

/// One finished episode as the summary lists it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EpisodeSummary {
    pub episode: u64,
    /// Seq of the last frame scored before the episode started, and when it ended.
    pub start_frame: u64,
    pub end_frame: u64,
    pub aborted: bool,
    pub evaluations: u32,
    pub frames: u32,
    pub seconds: f64,
    pub led_power: f32,
    pub exposure_us: f64,
    pub value: f64,
}

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct MissionSummary {
    pub frames_scored: u64,
    pub mean_score: f64,
    pub mean_exposure_us: f64,
    pub mean_led_power: f64,
    /// From a frame's arrival at the scorer to its Score, microseconds: mean, median and 99th
    /// percentile over the mission.
    pub mean_score_latency_us: f64,
    pub median_score_latency_us: f64,
    pub p99_score_latency_us: f64,
    pub episodes: Vec<EpisodeSummary>,
    pub frames_optimizing: u64,
}

/// The `q` quantile of sorted values (nearest rank); 0 for none, like the summary's means.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => 0.0,
        n => sorted[((n - 1) as f64 * q).round() as usize],
    }
}

pub struct Console {
    params: ConsoleParams,
    summary: MissionSummary,
    score_sum: f64,
    exposure_sum: f64,
    led_sum: f64,
    /// Every score's latency: a mission's few thousand frames, for the percentiles.
    latencies_us: Vec<f64>,
    last_score: Option<Score>,
    optimizing: Option<OptimizerStatus>,
    episode_start_frame: u64,
    last_draw: Instant,
    drawn: bool,
    scores_csv: Option<std::io::BufWriter<std::fs::File>>,
}

impl Console {
    fn draw(&mut self) {
        if self.params.refresh_ms == 0
            || self.last_draw.elapsed() < Duration::from_millis(self.params.refresh_ms)
        {
            return;
        }
        self.last_draw = Instant::now();
        let Some(score) = &self.last_score else {
            return;
        };
        let state = match &self.optimizing {
            Some(status) => format!(
                "OPTIMIZING ep {} {}/{}",
                status.episode, status.evaluations, status.max_evaluations
            ),
            None => "NORMAL".to_owned(),
        };
        let line = format!(
            "frame {:>6}  {:<22} M {:>8.4}  P {:>4.2}  Δt {:>6.2} ms  episodes {}",
            score.frame_seq,
            state,
            score.value,
            score.led_power,
            score.exposure_us / 1000.0,
            self.summary.episodes.len()
        );
        let mut stderr = std::io::stderr().lock();
        let _ = write!(stderr, "\r{line:<100}");
        let _ = stderr.flush();
        self.drawn = true;
    }

    fn log_score(&mut self, score: &Score) -> Result<(), OperatorError> {
        let Some(out) = &mut self.scores_csv else {
            return Ok(());
        };
        let (state, episode) = match &self.optimizing {
            Some(status) => ("OPTIMIZING", status.episode),
            None => (
                "NORMAL",
                self.summary.episodes.last().map_or(0, |e| e.episode),
            ),
        };
        writeln!(
            out,
            "{},{},{},{},{state},{episode},{},{},{}",
            score.frame_seq,
            score.value,
            score.mean_repeatability,
            score.mean_reliability,
            score.exposure_us,
            score.gain_db,
            score.led_power
        )
        .map_err(|e| OperatorError::Failed(format!("cannot write the scores CSV: {e}")))
    }

    fn finish(&mut self) -> Result<(), OperatorError> {
        if let Some(out) = &mut self.scores_csv {
            out.flush()
                .map_err(|e| OperatorError::Failed(format!("cannot write the scores CSV: {e}")))?;
        }
        let frames = self.summary.frames_scored.max(1) as f64;
        self.summary.mean_score = self.score_sum / frames;
        self.summary.mean_exposure_us = self.exposure_sum / frames;
        self.summary.mean_led_power = self.led_sum / frames;
        self.summary.mean_score_latency_us = self.latencies_us.iter().sum::<f64>() / frames;
        self.latencies_us.sort_by(f64::total_cmp);
        self.summary.median_score_latency_us = percentile(&self.latencies_us, 0.5);
        self.summary.p99_score_latency_us = percentile(&self.latencies_us, 0.99);
        let mut stderr = std::io::stderr().lock();
        if self.drawn {
            let _ = writeln!(stderr);
        }
        let s = &self.summary;
        let _ = writeln!(
            stderr,
            "mission summary: {} frames scored, mean M {:.4}, mean Δt {:.2} ms, mean LED {:.2}, frame→score {:.1} ms (median {:.1}, p99 {:.1}), {} episodes ({} frames optimizing)",
            s.frames_scored,
            s.mean_score,
            s.mean_exposure_us / 1000.0,
            s.mean_led_power,
            s.mean_score_latency_us / 1000.0,
            s.median_score_latency_us / 1000.0,
            s.p99_score_latency_us / 1000.0,
            s.episodes.len(),
            s.frames_optimizing
        );
        for episode in &s.episodes {
            let _ = writeln!(
                stderr,
                "  episode {:>2}: {} evaluations, {} frames ({:.2} s) → P {:.2}, Δt {:.2} ms, M {:.4}{}",
                episode.episode,
                episode.evaluations,
                episode.frames,
                episode.seconds,
                episode.led_power,
                episode.exposure_us / 1000.0,
                episode.value,
                if episode.aborted { " (aborted)" } else { "" }
            );
        }
        if let Some(path) = &self.params.summary_json {
            let json = serde_json::to_string_pretty(&self.summary)
                .map_err(|e| OperatorError::Failed(format!("cannot encode the summary: {e}")))?;
            std::fs::write(path, json).map_err(|e| {
                OperatorError::Config(format!(
                    "cannot write the summary to {}: {e}",
                    path.display()
                ))
            })?;
        }
        Ok(())
    }
}

impl Operator for Console {
    const NAME: &'static str = "report/console";
    const DOC: &'static str = "Live one-line mission status on stderr and a summary of scores and episodes when the graph stops.";
    const INPUTS: &'static [PortDecl] = &[
        PortDecl::required("scores", MessageKind::Score, "every frame's score"),
        PortDecl::optional("status", MessageKind::OptimizerStatus, "episode progress"),
    ];
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = ConsoleParams;

    fn new(params: ConsoleParams, _ctx: &mut Context) -> Result<Self, OperatorError> {
        if !(params.fps.is_finite() && params.fps > 0.0) {
            return Err(OperatorError::Config(format!(
                "fps {} must be > 0",
                params.fps
            )));
        }
        let scores_csv = match &params.scores_csv {
            Some(path) => {
                let mut file = std::fs::File::create(path)
                    .map(std::io::BufWriter::new)
                    .map_err(|e| {
                        OperatorError::Config(format!("cannot create {}: {e}", path.display()))
                    })?;
                // The frame's settings go last, so readers of the first six columns by position
                // (older tools) keep working.
                writeln!(
                    file,
                    "frame_seq,value,mean_repeatability,mean_reliability,state,episode,exposure_us,gain_db,led_power"
                )
                .map_err(|e| {
                    OperatorError::Config(format!("cannot write {}: {e}", path.display()))
                })?;
                Some(file)
            }
            None => None,
        };
        Ok(Self {
            scores_csv,
            params,
            summary: MissionSummary::default(),
            score_sum: 0.0,
            exposure_sum: 0.0,
            led_sum: 0.0,
            latencies_us: Vec::new(),
            last_score: None,
            optimizing: None,
            episode_start_frame: 0,
            last_draw: Instant::now() - Duration::from_secs(1),
            drawn: false,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input {
                input: "scores",
                data,
            } => {
                let score = expect_message::<Score>("scores", data)?;
                self.summary.frames_scored += 1;
                self.score_sum += score.value;
                self.exposure_sum += score.exposure_us;
                self.led_sum += score.led_power as f64;
                self.latencies_us.push(score.latency_us);
                if self.optimizing.is_some() {
                    self.summary.frames_optimizing += 1;
                }
                self.log_score(&score)?;
                self.last_score = Some(score);
                self.draw();
            }
            Event::Input {
                input: "status",
                data,
            } => {
                let status = expect_message::<OptimizerStatus>("status", data)?;
                match OptimizerState::try_from(status.state) {
                    Ok(OptimizerState::Optimizing) => {
                        if self.optimizing.is_none() {
                            self.episode_start_frame = self.last_score.map_or(0, |s| s.frame_seq);
                        }
                        self.optimizing = Some(status);
                    }
                    Ok(state @ (OptimizerState::Normal | OptimizerState::Aborted)) => {
                        self.optimizing = None;
                        self.summary.episodes.push(EpisodeSummary {
                            episode: status.episode,
                            start_frame: self.episode_start_frame,
                            end_frame: self.last_score.map_or(0, |s| s.frame_seq),
                            aborted: state == OptimizerState::Aborted,
                            evaluations: status.evaluations,
                            frames: status.frames,
                            seconds: status.frames as f64 / self.params.fps,
                            led_power: status.best_led_power,
                            exposure_us: status.best_exposure_us,
                            value: status.best_value,
                        });
                    }
                    Err(code) => tracing::warn!(code, "unknown optimiser state"),
                }
            }
            Event::Stop => return self.finish(),
            _ => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn percentiles_pick_the_nearest_rank_of_sorted_values() {
        let values: Vec<f64> = (1..=200).map(f64::from).collect();
        assert_eq!(percentile(&values, 0.5), 101.0);
        assert_eq!(percentile(&values, 0.99), 198.0);
        assert_eq!(percentile(&values, 1.0), 200.0);
        assert_eq!(percentile(&[7.0], 0.99), 7.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
