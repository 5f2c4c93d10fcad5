# Baseline "AE & P=0" of the NightHawk paper: the camera's own auto-exposure (50 % mean grey)
# with the LED fixed at off, no optimiser. Same culvert and seed as dataflow.yaml, in
# lockstep: the next frame is rendered once the last one is scored.
name: culvert-ae-led-off
nodes:
  - id: camera
    operator: capture/sim
    params: { mode: lockstep, width: 640, height: 480, fps: 30, seed: 7, auto_exposure: true, led_power: 0 }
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
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores }
