# flightapp land --config configs/boat.yaml
#
# Every key is optional: a missing key takes the code's default, which is the value shown here
# unless its comment says "default ...". Unknown keys and bad values
# are errors at start-up (exit code 2; nothing is connected or armed). Units are in the names.
# Numbers are numbers (not "10", and not true for 1); no NaN/inf; no YAML aliases or repeated keys.
# This file flies against the stub: `flightapp sim --mavlink udpout:127.0.0.1:14540` in another
# terminal. On a drone, change vehicle.url and camera.*.

vehicle:
  url: udpin://0.0.0.0:14540      # MAVSDK URL: udpin://IP:PORT (listen), udpout://IP:PORT,
                                  # tcpin/tcpout://IP:PORT (IP: an IPv4 address, PORT 1..65535),
                                  # serial:///dev/ttyAMA0:921600 (a Pi's UART to the autopilot;
                                  # the baud rate is optional)
  autopilot: px4                  # px4 | ardupilot (which failsafe parameters to read and check)
  system_id: 1                    # the app's own MAVLink system id (what it sends as)
  target_system_id: null          # the vehicle's MAVLink system id, 1..255; null: the first
                                  # autopilot seen, then locked to it for the flight
  component_id: 195               # MAV_COMP_ID_ONBOARD_COMPUTER
  connect_timeout_s: 30.0         # no autopilot by then: exit with an error, nothing armed
  health_timeout_s: 60.0          # armable + global position + home, or refuse to arm
  command_timeout_s: 5.0          # per command (MAVSDK itself gives up after 2 s)

camera:
  kind: stub                      # stub | mjpeg | device | url | file | gstreamer
  source: http://127.0.0.1:8554/stream   # device: 0 or /dev/video0; url: rtsp://...;
                                  # file: path; gstreamer: a pipeline ending in appsink
  width_px: 640                   # the resolution it delivers (the model must match it)
  height_px: 480
  hfov_deg: 90.0                  # horizontal field of view of the lens

controller:
  kind: p                         # p (baseline P-controller) | actor (trained DDPG, ONNX) |
                                  # track (deck estimator + velocity feed-forward; its limits
                                  # in flightapp/policy/track.py TrackGains; capped by
                                  # safety.max_horizontal_speed_m_s) | landing_target
                                  # (track's estimator; the descent flown by the autopilot's
                                  # precision landing fed LANDING_TARGET: PX4 AUTO.PRECLAND,
                                  # ArduCopter LAND with PLND_ENABLED=1, PLND_TYPE=1)
  model: models/actor.onnx        # for `actor`; its .json metadata must match this app
  p_gain_per_s: 0.5               # P-controller: m/s per metre of offset
  max_speed_m_s: 0.25             # P-controller limit (the paper scales its actor to 0.25 m/s)

mission:
  takeoff_alt_m: 10.0             # above home
  descent_rate_m_s: 0.3           # constant descent while the boat is centred (the paper: vz)
  search_speed_m_s: 1.0           # expanding-square search when the boat is not in view
  search_leg_m: 4.0               # its first leg (<= the camera footprint's width)
  control_rate_hz: 20.0           # >= 20
  tick_on_frame: true             # track / landing_target: tick on each new frame (p, actor: timer)
  flight_timeout_s: 600.0         # the whole landing; then return to launch

detector: {}                      # detector parameter overrides, checked at start-up: names,
                                  # types and bounds in flightapp/vision/detector_params.py;
                                  # kind: hybrid (default: the deck's paint where found, else the
                                  # paint-free water model) | water_model | classic | learned (a
                                  # network trained on renders) | hybrid_learned (DETECTOR.md)
safety:                           # supervisor thresholds: every key and its reason in docs/SAFETY.md
  search_altitude_m: 10.0         # climb back here after losing the boat (a wider view)
  max_frame_age_s: 0.3            # older frames are never steered on
  camera_timeout_s: 2.0           # no frame for this long: climb; 3 s more: hold, then return
  max_attempts: 10                # the paper's episodes; then hold and return (never ditch)
  final_descent_height_m: 1.5     # below this, losing sight does not abort: the deck fills the
                                  # view (the detector loses the boat at ~1.2 m; DETECTOR.md);
                                  # default 0.6 (near ArduPilot's PLND_ALT_MIN 0.75 m)
  final_jump_max_m: 0.3           # in the final descent a detection this far (m) from the last
                                  # admitted one is not flown by p/actor (a false answer near
                                  # the deck; track's estimator has its own gate)
  fence_radius_m: 30.0            # from home; checked on the predicted stopping point
  fence_max_alt_m: 40.0
  battery_warn_frac: 0.30         # return
  battery_critical_frac: 0.15     # land if over the deck, else return
  shutdown_action: return         # Ctrl-C / SIGTERM in the air (over the deck: land)

log:
  dir: out/flights                # one directory per flight: ticks.jsonl, events.jsonl, summary
  plots: true

operator:                         # besides STATUSTEXT and the terminal line (README)
  video_port: null                # the annotated video (MJPEG over HTTP, a browser) on this TCP
                                  # port, e.g. 8090; null: off. A port in use: exit 2 at start-up
  video_bind: 127.0.0.1           # this machine only; 0.0.0.0 (every interface) must be chosen
  video_fps: 5.0                  # frames drawn and sent a second, at most 10
