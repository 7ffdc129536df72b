"""The few numbers several parts must agree on, defined once.

The camera: 640×480 with a 90° horizontal field of view (AirSim's default camera, which the
paper used; typical companion cameras are 60–90°). The control loop: 20 Hz (PX4 needs > 2 Hz in
offboard; the design asks for 20). The app's config, the stub's camera and scenario, the
training environment, the detector's error model and the controllers take their defaults from
here; a different camera or rate is a config key, not an edit.
"""

from __future__ import annotations

CAMERA_WIDTH_PX = 640
CAMERA_HEIGHT_PX = 480
CAMERA_HFOV_DEG = 90.0
CONTROL_RATE_HZ = 20.0
CONTROL_PERIOD_S = 1.0 / CONTROL_RATE_HZ
