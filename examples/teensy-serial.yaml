# The paper's LED on the bench: a dimmable LED behind the reference implementation's Teensy
# firmware on USB serial (one line per setpoint, the 8-bit duty 0–255 as ASCII), driven by the
# whole NightHawk loop, with capture/sim standing in for the paper's camera so that the LED side
# can be checked without one (examples/blackfly-aravis.yaml is the rig with its FLIR Blackfly S).
#
#   ls -l /dev/serial/by-id/            # the Teensy's stable name (usb-Teensyduino_…); use it as
#                                       # `device:` so a re-plug keeps the name
#   sudo usermod -aG dialout $USER      # once, for permission to open the tty (log in again)
#   nighthawk run examples/teensy-serial.yaml
#
# The simulated camera does not see the Teensy's light: its frames report the sim's own LED
# power (0), never the one asked for. So the start-up episode evaluates the current setting, sets
# the real LED to the optimiser's next ask (capped at max_power: 0.8, duty 204 at most), waits
# `timeout_frames` for a frame that shows it, aborts (logged "episode aborted") and puts the LED
# back to the last good setting; with no settled optimum the trigger stays quiet afterwards. What
# this graph checks is the LED side: the serial link, the max_power cap, the watchdog (safe_power
# after watchdog_ms without setpoints) and the safe level on Ctrl-C, SIGTERM or a crash. Without
# the Teensy the graph does not start (the error names the device); one unplugged while running
# is logged and re-opened with back-off while the loop goes on. RUST_LOG=nighthawk_led=debug
# shows the firmware's light-meter lines.
name: teensy-serial
nodes:
  - id: camera
    operator: capture/sim
    params: { mode: lockstep, width: 640, height: 480, fps: 30, seed: 7, exposure_us: 2000 }
    inputs: { control: actuate/camera_control, robot: optimize/robot }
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
    params: { max_evaluations: 20, n_initial: 5, fps: 30, led_power: [0, 1], exposure_us: [100, 30000], initial_exposure_us: 2000, timeout_frames: 30 }
    inputs: { events: trigger/events, scores: trigger/scores }
    outputs: [setpoints, optimum, status, robot]
  - id: actuate
    operator: actuate
    params:
      led: { driver: serial, device: /dev/ttyACM0, baud: 115200, max_power: 0.8, safe_power: 0, watchdog_ms: 1000 }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
