# Offline tuning on a recording: capture/replay plays recorded frames, with the exposure, gain and
# LED power each was taken with, through the scorer, the trigger and the episode driver; no light
# is driven (`led: { driver: none }`). Run from the repository root:
#
#   nighthawk sim --out results/recording --frames 300 --start-m -3 --auto-exposure --led-power 0.5
#   nighthawk run examples/replay-recording.yaml
#
# Any capture/sim graph records too: `mkdir -p results/run`, params `trace: results/run/frames.csv,
# record_frames: results/run/frames`, then `path: results/run` here. `path` also takes a folder of
# PNG/JPEG/TIFF images (played in name order; settings unknown, NaN, unless the replay's
# exposure_us/led_power/gain_db params say). Frames go one at a time, the next once the last is scored (`advance`), so a slow
# scorer drops nothing and every run scores the same frames.
#
# results/replay-scores.csv gets every frame's score with its recorded exposure_us and led_power,
# and the state the optimiser was in: compare scorers (swap score/r2d2's `model`/`objective`, or
# the node for score/mean-intensity, score/shim, …) on the same frames. A recording cannot be
# re-exposed, so an episode never sees frames with the settings it asks for: the start-up episode
# aborts after `timeout_frames` (logged "episode aborted"; it restores the last good setting) and,
# with no settled optimum M*, the trigger does not fire again. Tuning ε and k needs the live loop.
name: replay-recording
nodes:
  - id: camera
    operator: capture/replay
    params: { path: results/recording }
    inputs: { advance: score/scores }
    outputs: [frames]
  - id: small
    operator: downsample
    params: { width: 160, height: 120 }
    inputs: { frames: camera/frames }
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: { model: faster2d2, threads: 1 }
    inputs: { frames: small/frames }
    outputs: [scores]
  - id: trigger
    operator: trigger
    params: { epsilon_rel: 0.15, consecutive: 3, cooldown_frames: 15 }
    inputs: { scores: score/scores, optimum: optimize/optimum }
    outputs: [events, scores]
  - id: optimize
    operator: optimize
    params: { max_evaluations: 20, n_initial: 5, fps: 30, exposure_us: [100, 30000], timeout_frames: 10 }
    inputs: { events: trigger/events, scores: trigger/scores }
    outputs: [setpoints, optimum, status]
  - id: actuate
    operator: actuate
    params: { led: { driver: none } }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control]
  - id: console
    operator: report/console
    params: { fps: 30, scores_csv: results/replay-scores.csv, summary_json: results/replay-summary.json }
    inputs: { scores: score/scores, status: optimize/status }
