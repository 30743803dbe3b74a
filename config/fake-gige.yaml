# alignd on two fake GigE Vision cameras, as they are: no hardware needed.
#
#   tools/fake-cameras                       # ALIGND0 on 127.0.0.1, ALIGND1 on 127.0.0.2
#   alignd --config config/fake-gige.yaml --out /tmp/alignd-out
#   (Ctrl-C ends the session cleanly; tools/fake-cameras --stop ends the cameras)
#
# Discovery does not reach cameras on loopback, so both are opened by address.
# The serials are checked after opening (tools/fake-cameras gives them), so
# cameras swapped between the addresses are an error, not swapped images.
# The same config, with addresses or serials of real cameras, is the start of a
# real rig: see config/aravis-cameras.yaml. Every field: config/alignd.yaml.
calibration: fake-gige-calibration.yml   # 512x512, the fake cameras' region

cameras:
  - name: fake-left
    source: aravis
    aravis:
      address: 127.0.0.1
      serial: ALIGND0
      pixel_format: Mono8
      region: {x: 0, y: 0, width: 512, height: 512}
      # alignd sends TriggerSoftware to both cameras together, 5 times a
      # second; each frame carries the firing's trigger id and pairs match by it.
      trigger: {mode: software, rate: 5}
      buffers: 8
      reconnect: {initial_ms: 200, max_ms: 2000}
  - name: fake-right
    source: aravis
    aravis:
      address: 127.0.0.2
      serial: ALIGND1
      pixel_format: Mono8
      region: {x: 0, y: 0, width: 512, height: 512}
      trigger: {mode: software, rate: 5}
      buffers: 8
      reconnect: {initial_ms: 200, max_ms: 2000}

disparity:
  mode: fixed
  px: 4                     # the fake cameras see no scene: any shift will do

pipeline:
  overflow: drop_newest     # live cameras: capture never waits

storage:
  root: /tmp/alignd-fake-gige   # --out overrides
  format: pgm
  min_free_mb: 64

# A path any user may create (the default /run/alignd/ is made by systemd).
# `alignctl --socket /tmp/alignd-fake-gige.sock status` shows the health.
health:
  socket: /tmp/alignd-fake-gige.sock

log:
  level: info
