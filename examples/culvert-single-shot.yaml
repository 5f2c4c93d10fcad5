# NightHawk without stopping (`optimize/single-shot`): the simulated culvert mission of
# dataflow.yaml, never pausing the robot. Twice a second the optimiser searches LED power and
# exposure over virtual exposures of the latest frame (the frame re-lit and re-exposed from its
# metadata and the LED's share of the light, learnt from frames at different LED powers), each
# scored by R2D2 as the score node scores real frames and discounted by the blur the gait would
# cause; between decisions a fast loop holds the chosen brightness and LED/exposure ratio.
# Whether it beats AE & P=1: docs/experiments/culvert/single-shot/.
#
# wait_for_decision: the frame waits for its decision (and for the score σ̂ needs), so the same
# seed gives the same mission (lockstep); on a robot leave it false and the decisions run beside
# the frame loop.
name: culvert-single-shot
nodes:
  - id: camera
    operator: capture/sim
    params: { mode: lockstep, width: 640, height: 480, fps: 30, seed: 7, exposure_us: 2000, led_power: 1 }
    inputs:
      applied: actuate/applied
      control: actuate/camera_control
    outputs: [frames, motion]
  - id: small
    operator: downsample
    params: { width: 160, height: 120 }
    inputs: { frames: camera/frames }
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: { model: faster2d2, objective: guarded, threads: 1 }
    inputs: { frames: { source: small/frames, queue: lossless } }
    outputs: [scores]
  - id: optimize
    operator: optimize/single-shot
    params: { fps: 30, wait_for_decision: true, score: { model: faster2d2, objective: guarded, threads: 1 }, motion_blur: { image_width_px: 640 } }
    inputs:
      motion: camera/motion
      scores: score/scores
      frames: { source: small/frames, queue: lossless }
    outputs: [setpoints, status, optimum]
  - id: actuate
    operator: actuate
    params: { led: { driver: sim } }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control, applied]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
