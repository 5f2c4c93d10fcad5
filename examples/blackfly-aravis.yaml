# The paper's rig: a FLIR Blackfly S (USB3 Vision; GigE models work the same) through Aravis, and
# a dimmable LED behind the reference implementation's Teensy firmware on USB serial (one line per
# setpoint, the 8-bit duty 0–255 as ASCII), driven by the whole NightHawk loop.
#
#   arv-tool-0.8                          # the camera's Aravis id, e.g. FLIR-Blackfly S BFS-U3-16S2M-12345678
#   arv-tool-0.8 -n ID control ExposureTime ExposureAuto Gain PixelFormat AcquisitionFrameRate ChunkModeActive
#   arv-viewer-0.8                        # a live image to check focus and the rate; close it before
#                                         # the graph: a camera has one controller at a time
#   ls -l /dev/serial/by-id/              # the Teensy's stable name (usb-Teensyduino_…) for `device:`
#   nighthawk run examples/blackfly-aravis.yaml
#
# Set `camera:` to the id (or the serial number, or a GigE camera's IP address) when more than one
# camera is attached; unset, the first camera found is used. The camera reports the exposure each
# frame was taken with (ChunkExposureTime where it has chunk data: the start-up log says
# chunk_exposure=true) and, through actuate's `applied`, the LED power in effect when the frame's
# exposure began; the optimiser waits for frames that show its setting. gain_db 0 is applied at
# start through the camera's Gain (dB) and kept equal to the optimiser's gain_db_fixed (0). At
# 30 fps the exposure is bounded by the frame period (33 ms) less the readout margin. Unplugging the
# camera is logged ("camera lost") and it is reopened with back-off (0.5 s doubling to 8 s) while the
# graph runs; the LED side re-opens its serial port the same way, and goes to safe_power on Ctrl-C,
# on a crash and after watchdog_ms without setpoints.
name: blackfly-aravis
nodes:
  - id: camera
    operator: capture/aravis
    params: { pixel_format: mono8, fps: 30, exposure_us: 2000, gain_db: 0 }
    inputs: { applied: actuate/applied, control: actuate/camera_control }
    outputs: [frames]
  - id: small
    operator: downsample
    params: { width: 160, height: 120 }
    inputs: { frames: camera/frames }
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: { model: faster2d2, objective: guarded, threads: 1 }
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
    inputs: { events: trigger/events, scores: trigger/scores, params: bridge/params }
    outputs: [setpoints, optimum, status]
  - id: actuate
    operator: actuate
    params:
      led: { driver: serial, device: /dev/ttyACM0, baud: 115200, max_power: 1.0, safe_power: 0, watchdog_ms: 1000 }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control, applied]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
  - id: bridge
    operator: bridge/zenoh
    # Mutual TLS with access control, from `nighthawk security init security --robot spot`.
    params: { robot: spot, zenoh: { config: security/robot.json5 } }
    inputs:
      scores: score/scores
      status: optimize/status
      optimum: optimize/optimum
      applied: actuate/applied
      preview: small/frames
    outputs: [optimize, params]
