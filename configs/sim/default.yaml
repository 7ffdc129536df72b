# The stub's default scenario: a static boat in a light sea, no wind.
# Every key is optional; see sitl_stub/scenario.py and docs/SIMULATION.md.
seed: 0
vehicle: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}   # starts resting on the launch pad at home
pad: {height_m: 1.0, size_m: 2.0}                       # a pier / mother-ship deck, 1 m above the water
boat:
  north_m: 6.0
  east_m: 3.0
  heading_deg: 30.0
  motion: static        # static | straight | circle | random
  speed_m_s: 0.0
sea: {state: 1}         # Douglas sea state 0..5
wind: {speed_m_s: 0.0, from_deg: 0.0, gust_sigma_m_s: 0.0}
camera: {width_px: 640, height_px: 480, hfov_deg: 90.0, fps: 30.0, jpeg_quality: 85}
params: {}              # autopilot parameter overrides, e.g. {MIS_TAKEOFF_ALT: 10.0}
faults: []              # e.g. [{at_s: 40, kind: camera_blackout, duration_s: 3}]
