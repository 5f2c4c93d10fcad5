# The graph of seed 1's single-shot mission (`nighthawk experiment culvert --seeds 1`), made from
# examples/culvert-single-shot.yaml; run.sh sets the trace and stops after 700 frames. The lockstep
# clock waits for the graph as long as it takes: a frame rendered on a timeout would depend on the load.
name: experiment-nighthawk-single-shot
nodes:
  - { id: camera, operator: "capture/sim", params: { mode: lockstep, width: 320, height: 240, fps: 30, seed: 1, pipe_length_m: 66, speed_m_s: 0.4, exposure_us: 2000, led_power: 1, lockstep_timeout_ms: 120000 }, inputs: { applied: "actuate/applied", control: "actuate/camera_control" }, outputs: [frames, motion] }
  - { id: small, operator: downsample, params: { width: 160, height: 120 }, inputs: { frames: "camera/frames" }, outputs: [frames] }
  - { id: score, operator: "score/r2d2", params: { model: faster2d2, objective: guarded, threads: 1 }, inputs: { frames: { source: "small/frames", queue: lossless } }, outputs: [scores] }
  - { id: optimize, operator: "optimize/single-shot", params: { fps: 30, wait_for_decision: true, score: { model: faster2d2, objective: guarded, threads: 1 }, motion_blur: { hfov_deg: 63.7, image_width_px: 320 } }, inputs: { motion: "camera/motion", scores: "score/scores", frames: { source: "small/frames", queue: lossless } }, outputs: [setpoints, status, optimum] }
  - { id: actuate, operator: actuate, params: { led: { driver: sim } }, inputs: { setpoints: "optimize/setpoints" }, outputs: [camera_control, applied] }
  - { id: console, operator: "report/console", params: { refresh_ms: 0, fps: 30 }, inputs: { scores: "score/scores", status: "optimize/status" } }
