# alignd daemon configuration — every field, with its default and range.
# Relative paths are relative to the directory of this file.
# Start: alignd --config /etc/alignd/alignd.yaml
# A wrong field stops alignd at start with exit code 2 and a message naming it.

# Calibration of the rig (OpenCV FileStorage YAML/XML, the names of OpenCV's
# stereo calibration sample: M1 D1 M2 D2 (or K1 D1 K2 D2), R T, image_width and
# image_height (or imageSize); a third camera: M3 D3 R_13 T_13, ...).
# Required. Either one file, or the sample's two files:
#   calibration: {intrinsics: intrinsics.yml, extrinsics: extrinsics.yml}
calibration: calibration-example.yml

# The cameras, reference first (camera 0); every other camera is aligned to it.
# 2 to 8 entries. Each has `source:` (replay, aravis, v4l2) and a section of
# the same name with that source's fields.
cameras:
  - name: nir-left          # optional, for people
    # What the TIFF frames' metadata says about the camera (storage.format tiff;
    # all optional, absent: not written). Texts: printable ASCII without < > & " '.
    make: Example Optics    # EXIF Make
    model: NIR-1280         # EXIF Model
    band: NIR850            # XMP Camera:BandName
    wavelength_nm: 850      # XMP Camera:CentralWavelength, 100..100000 nm
    pixel_pitch_um: 4.8     # the sensor's pixel pitch, 0.1..1000 µm: with the calibration's
                            # focal length, EXIF FocalLength and FocalPlaneX/YResolution
    source: replay
    replay:
      # A video file (FFV1/MKV, AVI, MP4 through FFmpeg) or a directory of
      # images (PNG, TIFF, PGM; 8 or 16 bit mono) taken in name order. Required.
      path: ../demo-out/flight/cam0
      # Per-frame timestamps: CSV with a header and a column timestamp_ns (UTC).
      # Default: <dir>/timestamps.csv or <video>.csv when present.
      # timestamps: ../demo-out/flight/cam0/timestamps.csv
      rate: 0               # frames per second; 0 = the recorded rate (default 0)
      fast: false           # true: as fast as the pipeline takes frames (default false)
  - name: nir-right
    source: replay
    replay:
      path: ../demo-out/flight/cam1
  # A GigE Vision / USB3 Vision camera through Aravis 0.8 (source: aravis):
  # - source: aravis
  #   aravis:
  #     # Which camera: one of address, device_id, serial is required.
  #     address: 192.168.10.11   # IPv4; opened directly, no discovery (loopback, routed)
  #     # device_id: Basler-21234567   # Aravis id (arv-tool-0.8), found by discovery; not with address
  #     serial: "21234567"       # alone: found by discovery; with address/device_id: checked
  #                              # after opening, so swapped IP settings are an error
  #     pixel_format: Mono8      # Mono8 | Mono10 | Mono12 | Mono16 (10..16 bit kept as 16 bit) (default Mono8)
  #     region: {x: 0, y: 0, width: 0, height: 0}  # sensor region; width/height 0 = the largest from x/y
  #     exposure_us: 2000        # 1..1e8 µs, auto exposure off; absent: the camera's setting
  #     gain: 0                  # 0..1000 in the camera's unit (mostly dB), auto gain off; absent: keep
  #     frame_rate: 5            # free_run/hardware: AcquisitionFrameRate; absent: the camera's setting
  #     trigger:
  #       mode: software         # free_run | software | hardware (default free_run)
  #       rate: 5                # software (required): alignd sends TriggerSoftware to every
  #                              # software-triggered camera together at this rate (Hz, the same
  #                              # for all); frames carry the firing's trigger id, pairs match by it
  #       # source: Line1        # hardware: TriggerSource (default Line1)
  #       # activation: RisingEdge   # hardware: TriggerActivation (default RisingEdge)
  #     buffers: 8               # stream buffers allocated at (re)connection, 2..64 (default 8)
  #     packet_resend: true      # GigE: ask for lost packets again (default true); frames still
  #                              # incomplete are counted by status and never aligned
  #     clock_jump_ms: 500       # the camera's clock is watched against the host's: a frame whose
  #                              # camera time moved this much more or less than host time is a
  #                              # clock jump (health: clock_jumps, clock_jumps_backward,
  #                              # last_clock_jump_abs_ms; one log line). Pairing never uses camera
  #                              # time, so pairs go on; 0 = not watched (default 500)
  #     reconnect: {initial_ms: 500, max_ms: 5000}  # after control-lost: retry, doubling up to max

# The rig's name in the TIFF frames' XMP (Camera:RigName, with each camera's
# index as Camera:RigCameraIndex), for photogrammetry tools that group the
# bands of one capture. Optional; printable ASCII without < > & " '.
# rig:
#   name: alignd-nir-rig

# The rig's trigger line through libgpiod (optional; example: config/v4l2-gpio.yaml).
# Opened and started before the cameras, stopped after them. Camera sources that
# can (v4l2) label each frame with the id of the nearest pulse, and pairs are
# made by that id. Health: "trigger" (edges, pulses/events, missed_slots, lost).
# trigger:
#   mode: master            # master: alignd drives the line at rate_hz;
#                           # slave: alignd records a strobe's edges (default master)
#   chip: gpiochip0         # name, /dev path, label or number; absent: find the line by name
#   line: CAM_TRIG          # required: offset on the chip (a number) or the line's name
#   rate_hz: 5              # master: pulses per second, 0.001..10000 (default 5)
#   pulse_width_us: 1000    # master: active time per pulse, shorter than 1/rate_hz (default 1000)
#   edge: rising            # slave: rising | falling (default rising)
#   active_low: false       # default false
#   log_capacity: 1024      # pulses kept for labelling frames, 2..1048576 (default 1024)

# The disparity between camera 0 and camera 1 for the ground, in rectified
# pixels; every further camera is shifted by its own baseline's share.
disparity:
  mode: altitude            # fixed | altitude | auto (default fixed)
  # px: 14.0                # mode fixed: the disparity in pixels, -1000..1000 (default 0)
  altitude_m: 80            # mode altitude: height above flat ground (m), d = f*B/Z; 0.5..100000
  # mode auto: the disparity is measured from the aligned images (see tracker:)
  # and the maps are rebuilt when it moves. It starts from px, or from
  # altitude_m (d = f*B/Z) if given instead, else from 0. The index records
  # each set's disparity and its source (fixed/altitude, then tracked).

# The output geometry. rectified: every camera is rectified into the common
# frame of the stereo rectification (the published method, two remaps per pair).
# reference: the output keeps camera 0's own geometry and field of view, and
# every other camera is mapped straight into it with one map (undistort, the
# ground plane's homography at the disparity in use, its own lens); the
# disparity means the same ground in both modes. `alignd replay --align-mode`.
align:
  mode: rectified           # rectified | reference (default rectified)
  # reference_passthrough_px: 0.1  # mode reference: camera 0's image is written as
  #                         # it is (no remap) when undistorting it would move no
  #                         # pixel further than this, else it gets one
  #                         # undistort-only remap; >= 0 (default 0.1). A large
  #                         # value keeps camera 0's lens distortion in the output.

# The disparity tracker of `disparity.mode: auto` (ignored in the other modes).
# It runs off the align thread, on the quality stage.
tracker:
  every_n_frames: 2         # measure on every Nth frame set, >= 1
  downscale: 2              # 1, 2 or 4: measure on a copy shrunk by this factor
  band: 0.6                 # fraction (0, 1] of the valid overlap's height used, centred
  tile_size: 64             # tile side at the measuring scale: a power of two, 16..256
  min_confidence: 0.12      # per-tile phase-correlation peak energy, [0, 1)
  min_peak_ratio: 8.0       # per-tile peak over the correlation surface's spread, >= 0
  min_texture: 1.5          # per-tile intensity standard deviation (DN), >= 0
  min_tiles: 4              # fewer confident ground tiles: the measurement is rejected
  ground_cluster_px: 0.5    # half width of the ground cluster (px): trees/buildings fall outside
  window: 5                 # Hampel filter window (measurements), 1..101
  hampel_k: 3.0             # Hampel rejection, in robust standard deviations
  max_climb_rate_mps: 20.0  # fastest climb/descent (m/s): rate limit d^2 * this / (f*B); 0: use the next
  max_rate_px_per_s: 5.0    # rate limit of the filtered disparity (px/s) when max_climb_rate_mps is 0
  predict_intervals: 0.5    # request the trend predicted to when new maps come into use (the measured swap latency) plus this share of the sets they are used for after that, 0..10
  threshold_px: 0.1         # rebuild the maps when the filtered value moved this far (px)
  fit_plane: false          # also fit d(x, y) = a + b*x + c*y over the ground tiles

# Per-set quality: SSIM of the reference against each other camera over the
# valid overlap (the minimum over the cameras), written to the index columns
# ssim, ssim_scale and quality_flag, summarised in the health status.
quality:
  enabled: true             # false: no score (the ssim column stays empty)
  downscale: 2              # 1, 2 or 4: SSIM on a copy shrunk by this factor (recorded as ssim_scale)
  data_range: 0             # L of SSIM's constants; 0: by image type (255 or 65535)
  summary_window: 100       # frame sets in the rolling summary (health), 1..100000
  flag_below: 0.80          # sets scoring below this get quality_flag "low" (stored all the same)

# The frame path: pools and queues are allocated once at start.
pipeline:
  raw_frames_per_camera: 8  # raw frames per camera in the pool, 2..256 (default 8)
  aligned_sets: 4           # aligned frame sets in the pool, 1..256 (default 4)
  queue_depth: 4            # depth of every queue between stages, 1..1024 (default 4)
  # What a full queue or an empty pool does: drop_newest (count and drop the
  # incoming frame; capture never stalls: live cameras) or block (the producer
  # waits; a replay loses nothing). Default: block when every camera is a
  # replay, else drop_newest.
  # overflow: drop_newest
  # The remap kernel: fast (SIMD through Highway, bit-identical to cv::remap
  # on the same fixed-point maps, several times cheaper) or opencv (cv::remap).
  remap: fast               # default fast
  # OpenCV's worker threads for the remaps, map building and the tracker:
  # 1 = each stage on its own thread (the least CPU per set; the real-time
  # placement below then covers the remap), 0 = one per core (shorter align
  # time, more CPU), or a count up to 256 (default 1).
  worker_threads: 1
  pairing_tolerance_ms: 0   # frames whose capture times are closer than this pair; 0 = a quarter of the frame period (default 0)
  pairing_max_wait_ms: 0    # live: how long a frame waits for its partners; 0 = two frame periods

# Where aligned frames go: one directory per recording session under `root`.
storage:
  root: /var/lib/alignd     # output root (default /var/lib/alignd); --out overrides
  format: pgm               # pgm | tiff | png (default pgm; all lossless)
  png_level: 1              # PNG compression 0..9 (default 1)
  preview_every: 0          # overlay preview (reference green, other magenta) of every Nth set; 0 = none
  tiff_compression: none    # format tiff: none | deflate | zstd (lossless, with the predictor; default none)
  tiff_level: 1             # deflate 1..9, zstd 1..19 (default 1: fastest)
  # Writing stops (state storage_full, sets counted as not stored) while less
  # than this is free, so the rest of the system keeps working; it resumes by
  # itself when space is back. 0 = write until the filesystem is full.
  min_free_mb: 300          # default 300
  free_check_ms: 1000       # statvfs at most this often; in between the writer counts what it wrote
  # Durability (what a power cut can lose; see docs/output.md, "Durability"):
  #   none         no flush while recording
  #   index        one syncfs() of files, directories and index every fsync_interval_ms,
  #                when storage fills and at shutdown: at most that long is lost (default)
  #   every_frame  fdatasync of every file before its rename and of the index row
  fsync: index
  fsync_interval_ms: 1000   # default 1000
  # Each camera's frame as captured (before alignment) beside the aligned one,
  # as raw/cam<i>/<seq>.<ext>, so that a session can be re-aligned later bit for
  # bit (`alignd replay --session DIR --out OUT`); the index gets the columns
  # disparity_exact, disparity_base_exact, disparity_offset_exact and
  # raw_cam<i>. Doubles what a set takes on disk.
  raw:
    enabled: false          # default false
    format: pgm             # pgm | tiff | png (default: the same as `format`)

# Health and control socket (Unix domain, mode 0660). --socket overrides.
health:
  socket: /run/alignd/alignd.sock   # default /run/alignd/alignd.sock
  max_clients: 32           # clients served at once; more get an error and are closed, 1..1024 (default 32)
  # READY=1 goes to systemd at the first aligned frame set, or after this many
  # seconds without one (then in state degraded, so a late camera does not
  # fail the start; the watchdog takes over from there). Default 30.
  ready_timeout_s: 30
  # No frame set written for longer than this is a stall: state degraded and
  # no WATCHDOG=1, so systemd restarts the service. 0 = half of WatchdogSec.
  stall_limit_s: 0

log:
  level: info               # trace | debug | info | warn | error (default info)

# Real-time placement of the threads (default: none; see docs/realtime.md, "Real-time
# setup"). Per thread role: cpus, a CPU list as taskset takes it ("2", "2-3",
# "0,2-3"; default: any CPU), and priority, 1..99 for SCHED_FIFO at that
# priority (default 0: the normal scheduler). Applied when permitted (the unit
# sets LimitRTPRIO=50 and LimitMEMLOCK=infinity), otherwise left as it is and
# reported; the health report shows what took effect.
# capture: the cameras' delivery threads; pairing: matches frames into sets;
# align: remaps; writer: writes the files.
realtime:
  # capture: {cpus: "1", priority: 40}
  # pairing: {cpus: "2", priority: 30}
  # align:   {cpus: "3", priority: 20}
  # writer:  {cpus: "1-2", priority: 0}
  mlockall: false           # lock all memory (MCL_CURRENT|MCL_FUTURE): no page faults in flight (default false)
