# dataflow.yaml with the robot's pause/resume going through the Spot sidecar:
# optimize → robot/spot → Zenoh spot/spot/cmd → hw-bridge/spot/sidecar → acknowledgement. Start the
# sidecar beside it, on this machine (the bridge listens on loopback only):
#   hw-bridge/spot/sidecar --backend sim --connect tcp/127.0.0.1:7447    # simulated robot (this graph)
# On a real robot, or with the sidecar on another machine, use examples/culvert-secure.yaml:
# mutual TLS, and only the sidecar's certificate may acknowledge.
# With `--backend sim` the sidecar answers on spot/spot/sim, which robot/spot forwards to the
# simulated robot. Without a sidecar robot/spot waits `ack_timeout_ms`, logs it, and carries on.
name: culvert-spot
nodes:
  - id: camera
    operator: capture/sim
    params: { mode: lockstep, width: 640, height: 480, fps: 30, seed: 7, exposure_us: 2000 }
    inputs: { applied: actuate/applied, control: actuate/camera_control, robot: spot/robot }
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
    inputs: { scores: score/scores, optimum: optimize/optimum, command: bridge/optimize, params: bridge/params }
    outputs: [events, scores]
  - id: optimize
    operator: optimize
    params: { max_evaluations: 15, n_initial: 5, settle_frames: 1, fps: 30, led_power: [0, 1], exposure_us: [100, 30000], initial_exposure_us: 2000 }
    inputs: { events: trigger/events, scores: trigger/scores, params: bridge/params, hold: spot/hold }
    outputs: [setpoints, optimum, status, robot]
  - id: actuate
    operator: actuate
    params: { led: { driver: sim } }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control, applied]
  - id: spot
    operator: robot/spot
    # The same `zenoh:` as the bridge's: one session, which the sidecar connects to.
    params: { robot: spot, zenoh: { listen: ["tcp/127.0.0.1:7447"] }, ack_timeout_ms: 2000 }
    inputs: { robot: optimize/robot }
    outputs: [robot, hold]
  - id: bridge
    operator: bridge/zenoh
    params: { robot: spot, zenoh: { listen: ["tcp/127.0.0.1:7447"] } }
    inputs:
      scores: score/scores
      status: optimize/status
      optimum: optimize/optimum
      applied: actuate/applied
      preview: small/frames
    outputs: [optimize, params]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
