# flightapp land --config configs/boat.yaml
#
# Every key is optional: a missing key takes the default shown here. Unknown keys and bad values
# are errors at start-up (exit code 2; nothing is armed). Units are in the names.
# This file flies against the stub: `flightapp sim --mavlink udpout:127.0.0.1:14540` in another
# terminal. On a drone, change vehicle.url and camera.*.

vehicle:
  url: udpin://0.0.0.0:14540      # MAVSDK URL: udpin://IP:PORT (listen), udpout://IP:PORT,
                                  # serial:///dev/ttyAMA0:921600 (a Pi's UART to the autopilot)
  autopilot: px4                  # px4 | ardupilot (which failsafe parameters to read and check)
  system_id: 1                    # our MAVLink system id (the vehicle's, by convention)
  component_id: 195               # MAV_COMP_ID_ONBOARD_COMPUTER
  connect_timeout_s: 30.0         # no autopilot by then: exit with an error, nothing armed
  health_timeout_s: 60.0          # armable + global position + home, or refuse to arm
  command_timeout_s: 5.0          # per command (MAVSDK itself gives up after 2 s)

camera:
  kind: stub                      # stub | device | url | file | gstreamer
  source: http://127.0.0.1:8554/stream   # device: 0 or /dev/video0; url: rtsp://...;
                                  # file: path; gstreamer: a pipeline ending in appsink
  width_px: 640                   # the resolution it delivers (the model must match it)
  height_px: 480
  hfov_deg: 90.0                  # horizontal field of view of the lens
  max_frame_age_s: 0.3            # older frames are never steered on
  stall_timeout_s: 2.0            # no frame for this long: the camera is dead

controller:
  kind: p                         # p (baseline P-controller) | actor (trained DDPG, ONNX)
  model: models/actor.onnx        # for `actor`; its .json metadata must match this app
  p_gain_per_s: 0.5               # P-controller: m/s per metre of offset
  max_speed_m_s: 0.25             # P-controller limit (the paper scales its actor to 0.25 m/s)

mission:
  takeoff_alt_m: 10.0             # above home
  search_alt_m: 10.0              # where to climb back to after losing the boat (wider view)
  descent_rate_m_s: 0.3           # constant descent while tracking (the paper: constant vz)
  climb_rate_m_s: 0.5
  control_rate_hz: 20.0           # >= 20
  descent_cone: 0.25              # descend only while offset/height is below this (~14 deg)
  acquire_timeout_s: 60.0         # search this long for the boat, then return
  touchdown_height_m: 0.15
  flight_timeout_s: 600.0         # the whole landing; then return to launch

detector: {}                      # detector parameter overrides (see docs/DETECTOR.md)
safety: {}                        # supervisor thresholds (see docs/SAFETY.md)

log:
  dir: out/flights                # one directory per flight: ticks.jsonl, events.jsonl, summary
  plots: true
