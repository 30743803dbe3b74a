# alignd on two real GigE Vision (or USB3 Vision) cameras through Aravis 0.8.
# Every field: config/alignd.yaml. Start:
#   alignd --config /etc/alignd/aravis-cameras.yaml
#
# Finding the cameras: `arv-tool-0.8` (package aravis-tools) lists the cameras
# discovery finds, with their ids ("Vendor-SERIAL") and addresses;
# `arv-tool-0.8 -n Vendor-SERIAL control DeviceSerialNumber` reads a serial.
# A camera is named by serial (found by discovery, whatever address DHCP or
# the camera's persistent IP gave it), by device_id, or by address (opened
# directly, for cameras behind a router or when discovery is blocked); with an
# address and a serial, the serial is checked after opening, so swapped IP
# settings are an error instead of swapped images.
#
# Network (GigE): give each camera's NIC an MTU of 9000 and set the cameras'
# GevSCPSPacketSize to match (arv-tool-0.8 control GevSCPSPacketSize=8192),
# raise net.core.rmem_max (sysctl -w net.core.rmem_max=33554432). Lost packets
# are asked again (packet_resend); frames still incomplete are counted per
# camera (health: cameras[i].dropped.incomplete) and never aligned.
#
# Synchronisation: both cameras must expose at the same instant.
#   trigger.mode: hardware   (recommended in flight) a common trigger line
#     wired to both cameras' trigger inputs (Line1 here), driven by a pulse
#     generator, the autopilot's camera trigger, or alignd itself through a
#     GPIO of this computer (the `trigger:` section at the bottom). Exposure
#     starts on the edge in both cameras within microseconds.
#   trigger.mode: software   no wiring: alignd sends TriggerSoftware to both
#     cameras together at `rate`; they expose within a network round trip
#     (typically < 1 ms on a switch), and frames pair by the firing's id.
# Pairs are made by trigger id where frames carry one, else by host receive
# time within pipeline.pairing_tolerance_ms (each GigE camera has its own
# clock, so camera timestamps are not compared across cameras).
calibration: calibration.yml   # cv::stereoCalibrate of this rig, at the region below

cameras:
  - name: nir-left           # camera 0: the reference
    source: aravis
    aravis:
      serial: "21234567"     # quoted: a serial is a string (leading zeros)
      # address: 192.168.10.11   # instead of discovery; with serial: checked
      pixel_format: Mono12   # Mono8 | Mono10 | Mono12 | Mono16 (10..16 bit kept as 16 bit)
      region: {x: 0, y: 0, width: 1280, height: 1024}   # must match the calibration
      exposure_us: 2000      # fixed exposure, auto exposure off
      gain: 0                # dB on most cameras, auto gain off
      trigger:
        mode: hardware       # free_run | software | hardware
        source: Line1        # the camera's opto-isolated trigger input
        activation: RisingEdge
        # software instead:  {mode: software, rate: 5}
      buffers: 16
      packet_resend: true
      reconnect: {initial_ms: 500, max_ms: 5000}   # after control-lost, doubling
  - name: nir-right
    source: aravis
    aravis:
      serial: "21234568"
      pixel_format: Mono12
      region: {x: 0, y: 0, width: 1280, height: 1024}
      exposure_us: 2000
      gain: 0
      trigger: {mode: hardware, source: Line1, activation: RisingEdge}
      buffers: 16
      packet_resend: true
      reconnect: {initial_ms: 500, max_ms: 5000}

# The trigger line, when this computer drives the cameras' Line1 through a GPIO
# (libgpiod): one pulse per frame; health then shows trigger.edges and the
# pulses the line missed. Leave it out when an external source triggers.
# trigger:
#   mode: master
#   chip: gpiochip0
#   line: CAM_TRIG           # the line's name, or its offset on the chip
#   rate_hz: 5
#   pulse_width_us: 1000

disparity:
  mode: altitude
  altitude_m: 80

pipeline:
  overflow: drop_newest      # live cameras: capture never stalls
  pairing_tolerance_ms: 0    # 0: a quarter of the frame period

storage:
  root: /var/lib/alignd
  format: tiff
  tiff_compression: zstd
  min_free_mb: 300

health:
  socket: /run/alignd/alignd.sock

log:
  level: info
