# A UVC webcam and an LED dimmed by a Linux PWM channel (e.g. a Raspberry Pi or Jetson pin driving
# the LED driver's dim input): the whole NightHawk loop on cheap hardware. Not yet run against a
# real camera: capture/v4l2's control mapping, pixel conversion and device checks are tested, its
# streaming is not (README: "capture/v4l2 on a real camera").
#
#   v4l2-ctl --list-devices                         # which /dev/videoN captures (v4l-utils)
#   v4l2-ctl -d /dev/video0 --list-formats-ext      # the sizes and rates of YUYV / MJPG
#   v4l2-ctl -d /dev/video0 -c exposure_dynamic_framerate=0   # keep the frame rate fixed when
#                                                   # exposure is long (older kernels:
#                                                   # exposure_auto_priority=0)
#   ls /sys/class/pwm/                              # which pwmchipN; enable it in the device tree
#   nighthawk run examples/uvc-pwm.yaml
#
# The camera reports the exposure it accepted (exposure_time_absolute, 100 µs steps) and, through
# actuate's `applied`, the LED power in effect when each frame's exposure began; the optimiser
# waits for frames that show its setting. UVC cameras apply a new exposure a frame or two late,
# hence settle_frames: 2. V4L2 gain has no unit: the camera's gain is left alone and reported as
# 0 dB. At 30 fps the exposure is bounded by the frame period (33 ms) less the readout margin. The
# PWM channel is exported if it is not; writing sysfs needs root or a udev rule for
# SUBSYSTEM=="pwm", and the LED goes to safe_power on Ctrl-C, on a crash and after watchdog_ms
# without setpoints.
name: uvc-pwm
nodes:
  - id: camera
    operator: capture/v4l2
    params: { device: /dev/video0, width: 640, height: 480, fps: 30, format: yuyv, exposure_us: 10000 }
    inputs: { applied: actuate/applied, control: actuate/camera_control }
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
    params: { max_evaluations: 20, n_initial: 5, settle_frames: 2, fps: 30, led_power: [0, 1], exposure_us: [100, 30000], initial_exposure_us: 10000 }
    inputs: { events: trigger/events, scores: trigger/scores }
    outputs: [setpoints, optimum, status]
  - id: actuate
    operator: actuate
    params:
      min_exposure_us: 100
      led: { driver: pwm-sysfs, chip: 0, channel: 0, period_ns: 50000, max_power: 1, safe_power: 0, watchdog_ms: 1000 }
    inputs: { setpoints: optimize/setpoints }
    outputs: [camera_control, applied]
  - id: console
    operator: report/console
    params: { fps: 30 }
    inputs: { scores: score/scores, status: optimize/status }
