# The default NightHawk graph: the simulated culvert mission, closed loop.
#
#   camera ─frames→ small ─frames→ score ─scores→ trigger ─events, scores→ optimize ─setpoints→ actuate
#     ▲  ▲                                                                │ robot          │ led, camera_control
#     │  └───────────────────────── pause / resume ────────────────────────┘                │
#     └──────────────────────────────────── LED power, exposure ─────────────────────────────┘
#
# The bridge publishes telemetry over Zenoh on tcp/127.0.0.1:7447, loopback only (`nighthawk monitor`
# on this machine), and takes `cmd/optimize` / `cmd/params` (`nighthawk command`) into the trigger
# and the optimiser. To reach it from another machine, use mutual TLS: examples/culvert-secure.yaml.
#
# Foxglove: `live` serves the loop on ws://127.0.0.1:8765 (Foxglove: Open connection → Foxglove
# WebSocket; layout docs/foxglove-layout.json), and `record` writes the mission to
# results/missions/mission-<unix seconds>.mcap (Foxglove: Open local file), which capture/replay
# plays and `nighthawk score` re-scores. Both take the 160x120 frames the score sees.
#
# Lockstep: the simulator renders the next frame once actuate has answered the last one, so the
# same seed gives the same mission, frame for frame. `nighthawk operators` documents every param.
name: culvert
nodes:
  - id: camera
    operator: capture/sim
    params: { mode: lockstep, width: 640, height: 480, fps: 30, seed: 7, exposure_us: 2000 }
    inputs:
      applied: actuate/applied
      control: actuate/camera_control
      robot: optimize/robot
    outputs: [frames, motion]
  - id: small
    operator: downsample
    params: { width: 160, height: 120 }
    inputs: { frames: camera/frames }
    outputs: [frames]
  - id: score
    operator: score/r2d2
    # guarded: R2D2 keypoints discounted by the frame's SNR (README, "Choosing the objective");
    # `objective: mfeat` reproduces the paper.
    params: { model: faster2d2, objective: guarded, threads: 1 }
    inputs: { frames: { source: small/frames, queue: lossless } }
    outputs: [scores]
  - id: trigger
    operator: trigger
    # Half a second of walking before the first episode, for the motion-aware objective to measure.
    params: { epsilon_rel: 0.15, consecutive: 3, cooldown_frames: 15, startup_after_frames: 15 }
    inputs: { scores: score/scores, optimum: optimize/optimum, command: bridge/optimize, params: bridge/params }
    outputs: [events, scores]
  - id: optimize
    operator: optimize
    # 15 evaluations × 2 frames (the camera's one-frame latency + settle_frames) = 30 frames, 1 s at 30 fps.
    # Paused episodes with the motion-aware objective: each candidate discounted by the blur its
    # exposure would cause at the walk's measured motion, on the camera's 640 px frames. Of the
    # modes measured (docs/experiments/culvert/report.md: paused, walking, motion-aware), it has the
    # lowest VO failure (ORB 13.9 ± 1.3 %, KLT 7.7 ± 4.5 % against 19.2 and 25.7 % for the plain paused
    # mode) at 96 % of AE & P=1's LED energy. Adding the noise-aware early stop
    # (`early_stop_noise_sigmas: 2`, trigger `noise_sigmas: 3`) saves evaluations (13.1 ± 3.0 per
    # episode, 2.7 % of the mission paused against 3.1 %) but not VO failure (ORB 16.5 ± 2.1 %), so it
    # stays off here. On five seeds (docs/experiments/culvert/five-seeds) its KLT VO fails less than
    # AE & P=1's at the entrance and inside (−6.2 ± 4.2 and −4.5 ± 3.7 points per seed); ORB and AKAZE
    # show no difference there that five seeds resolve.
    # Not the single-shot mode (examples/culvert-single-shot.yaml, never pausing): on the held-out seeds
    # 4–8 (docs/experiments/culvert/single-shot/held-out) its v1 is worse than AE & P=1 for KLT in every
    # segment (l̄ 0.79×) and for ORB's VO outside (+18 points) at 88 % of its LED energy, and nothing is
    # better over the mission; v3, chosen on seeds 1–3, narrows KLT's loss (0.92×) but still loses ORB's
    # VO outside, where the score is flat over a brightness VO is not flat over; v5 (its default now:
    # ties broken towards AE's mean grey) is nowhere worse than v3 on the held-out seeds, but still
    # loses ORB's VO outside (+10.1 ± 3.9 points) and uses 89 % of AE & P=1's LED energy. v10
    # (single-shot/v10-held-out: ae_candidate, the LED unpriced) comes closest, but is still worse than
    # AE & P=1 for KLT's VO at the entrance (+0.9 ± 0.7) and better nowhere; this mode's KLT VO is
    # better than AE & P=1's at the entrance and inside.
    params: { max_evaluations: 15, n_initial: 5, settle_frames: 1, fps: 30, led_power: [0, 1], exposure_us: [100, 30000], initial_exposure_us: 2000, motion_blur: { image_width_px: 640 } }
    inputs: { events: trigger/events, scores: trigger/scores, params: bridge/params, motion: camera/motion }
    outputs: [setpoints, optimum, status, robot]
  - id: actuate
    operator: actuate
    params: { led: { driver: sim } }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control, applied]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
  - id: bridge
    operator: bridge/zenoh
    params: { robot: spot, zenoh: { listen: ["tcp/127.0.0.1:7447"] } }
    inputs:
      scores: score/scores
      status: optimize/status
      optimum: optimize/optimum
      applied: actuate/applied
      preview: { source: small/frames, queue: lossless }
    outputs: [optimize, params]
  - id: record
    operator: record/mcap
    # Every frame the score sees, lossless; zstd chunks of 1 MiB, a new file past 1 GiB.
    params: { path: results/missions/, max_file_bytes: 1073741824 }
    inputs:
      frames: { source: small/frames, queue: lossless }
      scores: score/scores
      status: optimize/status
      optimum: optimize/optimum
      setpoints: optimize/setpoints
      events: trigger/events
      robot: optimize/robot
      motion: camera/motion
  - id: live
    operator: report/foxglove
    params: { port: 8765 }
    inputs:
      frames: { source: small/frames, queue: lossless }
      scores: score/scores
      status: optimize/status
      optimum: optimize/optimum
      setpoints: optimize/setpoints
      events: trigger/events
      robot: optimize/robot
      motion: camera/motion
