calibration: cal.yml
cameras:
  - source: replay
    replay: {path: a}
  - source: replay
    replay: {path: b}
