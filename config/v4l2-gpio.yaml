# alignd on two V4L2 capture devices (e.g. MIPI CSI-2 NIR sensors, or HDMI /
# USB capture of cameras) exposed together by a GPIO trigger that alignd
# drives. Every field: config/alignd.yaml. Start:
#   alignd --config /etc/alignd/v4l2-gpio.yaml
#
# Finding the devices: `v4l2-ctl --list-devices`; name them by their stable
# /dev/v4l/by-path/ links, not /dev/videoN, whose numbers follow probe order.
# `v4l2-ctl -d DEV --list-formats-ext` shows formats and sizes,
# `v4l2-ctl -d DEV --list-inputs` and `--list-dv-timings` what input/dv_timings take.
#
# Synchronisation: the `trigger:` section drives one output line (the
# cameras' common trigger input) at rate_hz and records the time of each
# pulse. A frame's timestamp (from the driver: start of exposure or end of
# frame, as its flags say) minus trigger_offset_us is matched to the nearest
# pulse within trigger_tolerance_us: the frame carries that pulse's id and
# pairs are made by it, so frames of two different pulses are never paired.
# Health: trigger.edges grows at rate_hz; cameras[i].source_counters show
# frames with and without a trigger id.
calibration: calibration.yml   # cv::stereoCalibrate of this rig, 1280x1024

cameras:
  - name: nir-left
    source: v4l2
    v4l2:
      device: /dev/v4l/by-path/platform-fe800000.csi-video-index0
      pixel_format: Y10       # GREY | Y10 | Y12 | Y16 (kept as 16 bit) | YUYV | UYVY (luma)
      width: 1280
      height: 1024
      # input: 0              # VIDIOC_S_INPUT, where the device has several
      # dv_timings: {width: 1280, height: 1024, fps: 60}   # HDMI-style inputs
      buffer_count: 4
      poll_timeout_ms: 1000
      # Driver stamp - pulse edge: the exposure time plus the readout when the
      # driver stamps the end of frame. Measure it once: health shows frames
      # without a trigger id while it is wrong.
      trigger_offset_us: 0
      trigger_tolerance_us: 20000   # well under half the period (200 ms at 5 Hz)
  - name: nir-right
    source: v4l2
    v4l2:
      device: /dev/v4l/by-path/platform-fe801000.csi-video-index0
      pixel_format: Y10
      width: 1280
      height: 1024
      buffer_count: 4
      poll_timeout_ms: 1000
      trigger_offset_us: 0
      trigger_tolerance_us: 20000

# The rig's trigger line (libgpiod, /dev/gpiochipN).
trigger:
  mode: master                # master: alignd drives the line; slave: alignd
                              # listens to a strobe (edge) that a camera or an
                              # external clock drives
  chip: gpiochip0             # name, /dev path, label or number; absent: the
                              # line is looked up by name on every chip
  line: CAM_TRIG              # the line's name (gpioinfo) or its offset (a number)
  rate_hz: 5                  # master: pulses per second (the frame rate)
  pulse_width_us: 1000        # master: active time per pulse, below the period
  # edge: rising              # slave: the strobe edge that marks a frame
  active_low: false           # the line is active low
  log_capacity: 1024          # pulses kept for labelling frames

disparity:
  mode: altitude
  altitude_m: 80

pipeline:
  overflow: drop_newest

storage:
  root: /var/lib/alignd
  format: pgm

health:
  socket: /run/alignd/alignd.sock

log:
  level: info
