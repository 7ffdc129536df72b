"""The stub's camera: renders the world at the camera rate and serves it as MJPEG over HTTP.

Endpoints (loopback by default):

- ``GET /stream``: ``multipart/x-mixed-replace; boundary=frame``. Each part is one JPEG with the
  headers ``X-Frame-Seq`` (0, 1, 2, ... in capture order), ``X-Capture-Monotonic-S`` (the host's
  CLOCK_MONOTONIC, in seconds, at the instant the frame shows), ``X-Sim-Time-S`` and ``X-Truth``
  (compact JSON ground truth: boat centre ``u``/``v`` px, ``dx``/``dy`` from the image centre,
  ``in_view``, ``visible``, ``h`` = height above the deck). Browsers and ``cv2.VideoCapture`` open
  it as an ordinary MJPEG stream; ``flightapp.vision.mjpeg`` reads the headers too.
- ``GET /frame.jpg``: the newest frame alone (same headers).
- ``GET /truth``: the newest ground truth as JSON.
- ``POST /fault``: a JSON fault (see ``sitl_stub.scenario.Fault``), applied at once.
- ``GET /``: a page that shows the stream.

Rendering runs in its own thread from a snapshot taken in the simulation loop, so a slow frame
never stalls the MAVLink side: when rendering falls behind, the newest snapshot wins.
"""

from __future__ import annotations

import collections
import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import ValidationError

from sitl_stub.render import FrameInputs, Renderer, RenderParams, frame_inputs, ground_truth
from sitl_stub.scenario import Fault, FaultKind, Scenario, scenario_appearance
from sitl_stub.world import World

log = logging.getLogger("sitl_stub.camera")

BOUNDARY = "frame"
STALL_WAIT_S = 1.0
"""How long a stream client waits for a new frame before checking whether to stop."""


@dataclass(frozen=True)
class Snapshot:
    seq: int
    sim_time_s: float
    capture_monotonic_s: float
    inputs: FrameInputs


@dataclass(frozen=True)
class EncodedFrame:
    seq: int
    sim_time_s: float
    capture_monotonic_s: float
    jpeg: bytes
    truth: dict[str, Any]

    def headers(self) -> dict[str, str]:
        return {
            "X-Frame-Seq": str(self.seq),
            "X-Capture-Monotonic-S": f"{self.capture_monotonic_s:.6f}",
            "X-Sim-Time-S": f"{self.sim_time_s:.4f}",
            "X-Truth": json.dumps(self.truth, separators=(",", ":")),
        }


class CameraService:
    """Owns the render thread, the HTTP server and the optional recording."""

    def __init__(
        self,
        scenario: Scenario,
        world: World,
        host: str,
        port: int,
        record_path: Path | None = None,
        *,
        world_lock: threading.Lock,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        cam = scenario.camera
        self._period_s = 1.0 / cam.fps
        self._jpeg_quality = cam.jpeg_quality
        self._appearance = scenario_appearance(scenario)
        self._renderer = Renderer(
            world.params.camera,
            world.params.boat,
            RenderParams(noise_sigma=cam.noise_sigma, appearance=self._appearance),
            scenario.seed,
        )
        self._camera = world.params.camera
        self._boat = world.params.boat
        self._clock = clock
        self._world_lock = world_lock
        self._next_frame_s = 0.0
        self._seq = 0
        self._pending: Snapshot | None = None
        self._delayed: collections.deque[EncodedFrame] = collections.deque()
        self._latest: EncodedFrame | None = None
        self._cond = threading.Condition()
        self._stopping = threading.Event()
        self._blackout_until_s = -1.0
        self._delay_s = 0.0
        self._record_path = record_path
        self._writer: cv2.VideoWriter | None = None
        self.on_fault_request: Callable[[Fault], None] | None = None
        self._server = ThreadingHTTPServer((host, port), _make_handler(self))
        self._server.daemon_threads = True
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host!s}:{port}/stream"

    def start(self) -> None:
        self._open_recording()
        self._threads = [
            threading.Thread(target=self._render_loop, name="render", daemon=True),
            threading.Thread(target=self._server.serve_forever, name="http", daemon=True),
        ]
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stopping.set()
        with self._cond:
            self._cond.notify_all()
        self._server.shutdown()
        self._server.server_close()
        for t in self._threads:
            t.join(timeout=5.0)
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    # -- called from the simulation loop (world lock held) -------------------------------------
    def on_tick(self, world: World) -> None:
        if world.t_s + 1e-9 < self._next_frame_s:
            return
        self._next_frame_s = max(self._next_frame_s + self._period_s, world.t_s)
        snap = Snapshot(self._seq, world.t_s, self._clock(), frame_inputs(world))
        self._seq += 1
        with self._cond:
            self._pending = snap
            self._cond.notify_all()

    def apply_fault(self, fault: Fault) -> None:
        now = self._clock()
        if fault.kind == FaultKind.CAMERA_BLACKOUT:
            self._blackout_until_s = now + fault.duration_s
            log.warning("camera blackout for %.1f s", fault.duration_s)
        elif fault.kind == FaultKind.FRAME_DELAY:
            self._delay_s = max(0.0, fault.value)
            log.warning("camera frames delayed by %.3f s", self._delay_s)

    # -- render thread --------------------------------------------------------------------------
    def _render_loop(self) -> None:
        while not self._stopping.is_set():
            with self._cond:
                if self._pending is None:
                    # Poll faster while delayed frames wait for their release time.
                    self._cond.wait(timeout=0.005 if self._delayed else 0.05)
                snap, self._pending = self._pending, None
            if snap is not None:
                self._delayed.append(self._render(snap))
            self._release_due()

    def _render(self, snap: Snapshot) -> EncodedFrame:
        image = self._renderer.render(snap.inputs)
        truth = ground_truth(self._camera, self._boat, snap.inputs, self._appearance)
        self._record(image)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return EncodedFrame(
            snap.seq, snap.sim_time_s, snap.capture_monotonic_s, buf.tobytes(), truth_json(truth)
        )

    def _release_due(self) -> None:
        now = self._clock()
        while self._delayed and self._delayed[0].capture_monotonic_s + self._delay_s <= now:
            frame = self._delayed.popleft()
            if now < self._blackout_until_s:
                continue
            with self._cond:
                self._latest = frame
                self._cond.notify_all()

    def _open_recording(self) -> None:
        """Open the video file before any frame is rendered, so a bad path fails at start-up
        (and OpenCV's FFmpeg open, which takes a process-wide lock, never runs mid-flight)."""
        if self._record_path is None:
            return
        self._record_path.parent.mkdir(parents=True, exist_ok=True)
        fourcc = cv2.VideoWriter.fourcc(*"mp4v")
        size = (self._camera.width_px, self._camera.height_px)
        writer = cv2.VideoWriter(str(self._record_path), fourcc, 1.0 / self._period_s, size)
        if not writer.isOpened():
            raise OSError(f"cannot record the camera to {self._record_path}")
        self._writer = writer

    def _record(self, image: np.ndarray) -> None:
        if self._writer is not None:
            self._writer.write(image)

    # -- HTTP side --------------------------------------------------------------------------------
    def latest(self) -> EncodedFrame | None:
        with self._cond:
            return self._latest

    def wait_newer(self, seq: int, timeout_s: float) -> EncodedFrame | None:
        """The newest frame with a sequence number above ``seq``, or None on timeout/stop."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._stopping.is_set():
                if self._latest is not None and self._latest.seq > seq:
                    return self._latest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(timeout=remaining)
        return None

    @property
    def stopping(self) -> bool:
        return self._stopping.is_set()


def truth_json(truth: Any) -> dict[str, Any]:
    u, v = (float(c) for c in truth.centre_px)
    return {
        "u": round(u, 2),
        "v": round(v, 2),
        "dx": round(float(truth.dx_px), 2),
        "dy": round(float(truth.dy_px), 2),
        "in_view": bool(truth.in_view),
        "visible": round(float(truth.visible_fraction), 3),
        "h": round(float(truth.height_above_deck_m), 3),
    }


_INDEX = b"""<!doctype html><title>sitl_stub camera</title>
<body style="background:#222;color:#ddd;font-family:sans-serif">
<p>sitl_stub camera (MJPEG). <a href="/truth" style="color:#8cf">ground truth</a></p>
<img src="/stream" alt="camera stream"></body>"""


def _make_handler(service: CameraService) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.0"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("http %s", format % args)

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path == "/stream":
                self._stream()
            elif path == "/frame.jpg":
                self._single()
            elif path == "/truth":
                frame = service.latest()
                self._send(
                    HTTPStatus.OK,
                    "application/json",
                    json.dumps(frame.truth if frame else None).encode(),
                )
            elif path == "/":
                self._send(HTTPStatus.OK, "text/html", _INDEX)
            else:
                self._send(HTTPStatus.NOT_FOUND, "text/plain", b"not found\n")

        def do_POST(self) -> None:
            if self.path != "/fault":
                self._send(HTTPStatus.NOT_FOUND, "text/plain", b"not found\n")
                return
            length = int(self.headers.get("Content-Length") or 0)
            try:
                fault = Fault.model_validate_json(self.rfile.read(length))
            except ValidationError as e:
                self._send(HTTPStatus.BAD_REQUEST, "text/plain", f"{e}\n".encode())
                return
            if service.on_fault_request is None:
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain", b"no fault handler\n")
                return
            service.on_fault_request(fault)
            self._send(HTTPStatus.ACCEPTED, "application/json", fault.model_dump_json().encode())

        def _send(self, status: HTTPStatus, ctype: str, body: bytes) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def _single(self) -> None:
            frame = service.latest() or service.wait_newer(-1, STALL_WAIT_S * 3)
            if frame is None:
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain", b"no frame yet\n")
                return
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(frame.jpeg)))
            for k, v in frame.headers().items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(frame.jpeg)

        def _stream(self) -> None:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            seq = -1
            try:
                while not service.stopping:
                    frame = service.wait_newer(seq, STALL_WAIT_S)
                    if frame is None:
                        continue
                    seq = frame.seq
                    head = [
                        f"--{BOUNDARY}",
                        "Content-Type: image/jpeg",
                        f"Content-Length: {len(frame.jpeg)}",
                    ]
                    head += [f"{k}: {v}" for k, v in frame.headers().items()]
                    self.wfile.write(("\r\n".join(head) + "\r\n\r\n").encode())
                    self.wfile.write(frame.jpeg)
                    self.wfile.write(b"\r\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                return

    return Handler
