# The default NightHawk graph. Until the simulated culvert operators land (capture/sim, score/*,
# trigger, optimize, actuate), it is the installation check: a pattern source and a checking sink.
name: nighthawk
nodes:
  - id: camera
    operator: debug/pattern
    params: { width: 640, height: 480, fps: 30, frames: 300 }
    outputs: [frames]
  - id: check
    operator: debug/check
    params: { expect_frames: 300 }
    inputs:
      frames: { source: camera/frames, queue: latest }
