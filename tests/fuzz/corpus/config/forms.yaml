calibration: {intrinsics: i.yml, extrinsics: e.yml}
cameras:
  - source: aravis
    aravis: {id: x}
  - source: v4l2
    v4l2: {device: /dev/video0}
storage: {root: /data, format: tiff, tiff_codec: zstd, fsync: every_frame, min_free_mb: 0}
