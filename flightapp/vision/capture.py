"""Sources read through OpenCV (devices, files, network URLs, GStreamer) and the MJPEG reader.

``cv2.VideoCapture`` blocks, so each session owns one reader thread that opens the capture,
reads frames and releases it; the thread hands only the newest frame to the event loop. The
async side (``sources.StreamSource``) times stalls and reconnects. OpenCV's FFmpeg open takes a
process-wide lock (see ``sitl_stub.camera_server``), so opens happen in that thread with
``CAP_PROP_OPEN_TIMEOUT_MSEC`` / ``CAP_PROP_READ_TIMEOUT_MSEC`` set, never on the event loop.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import AsyncGenerator, Callable
from pathlib import Path

import cv2
import numpy as np

from flightapp.vision.frames import Frame
from flightapp.vision.mjpeg import MjpegConnection, StreamError
from flightapp.vision.sources import SourceOpenError, SourceOptions
from flightapp.vision.stream import StreamSource

log = logging.getLogger("flightapp.camera")

JOIN_TIMEOUT_S = 3.0
"""How long closing a session waits for its reader thread (a read blocked longer than this is
left to finish on its own; the thread then releases the capture)."""
_END = object()


def has_gstreamer() -> bool:
    """Whether this OpenCV was built with GStreamer (``cv2.getBuildInformation``)."""
    for line in cv2.getBuildInformation().splitlines():
        if line.strip().startswith("GStreamer:"):
            return "YES" in line.split(":", 1)[1]
    return False


Opener = Callable[[], cv2.VideoCapture]


class CaptureSource(StreamSource):
    """Frames from a ``cv2.VideoCapture`` that ``opener`` makes (see ``open_source``)."""

    def __init__(
        self,
        name: str,
        opener: Opener,
        options: SourceOptions | None = None,
        *,
        is_file: bool = False,
    ) -> None:
        super().__init__(name, options)
        self._opener, self._is_file = opener, is_file

    def _open(self) -> cv2.VideoCapture:
        try:
            cap = self._opener()
        except cv2.error as e:
            raise SourceOpenError(f"{self.name}: OpenCV failed to open it: {e}") from e
        if not cap.isOpened():
            cap.release()
            raise SourceOpenError(f"{self.name}: OpenCV could not open it")
        return cap

    async def _session(self) -> AsyncGenerator[Frame | None, None]:
        cap = await asyncio.to_thread(self._open)
        loop = asyncio.get_running_loop()
        ready = asyncio.Event()
        slot: list[object] = []
        stop = threading.Event()

        def deliver(item: object) -> None:
            if isinstance(item, Frame):
                slot[:] = [item]  # newest wins: an unread frame is replaced
            else:  # the end or an error comes after the frame not yet read, never instead
                slot[:] = [x for x in slot if isinstance(x, Frame)] + [item]
            ready.set()

        def post(item: object) -> bool:
            try:
                loop.call_soon_threadsafe(deliver, item)
            except RuntimeError:  # the loop is closed: nobody is reading any more
                return False
            return True

        thread = threading.Thread(
            target=self._read_loop,
            args=(cap, post, stop, self.next_seq),
            name=f"capture {self.name}",
            daemon=True,
        )
        thread.start()
        try:
            yield None
            while True:
                await ready.wait()
                ready.clear()
                while slot:
                    item = slot.pop(0)
                    if item is _END:
                        return
                    if isinstance(item, Frame):
                        yield item
                    elif isinstance(item, Exception):
                        raise item
        finally:
            stop.set()
            await asyncio.shield(asyncio.to_thread(thread.join, JOIN_TIMEOUT_S))
            if thread.is_alive():
                log.warning("camera %s: the reader is blocked in OpenCV; left to finish", self.name)

    def _read_loop(
        self,
        cap: cv2.VideoCapture,
        post: Callable[[object], bool],
        stop: threading.Event,
        first_seq: int,
    ) -> None:
        """Reader thread: read, stamp, hand over; pace a file to its frame rate if asked."""
        opts = self.options
        fps = float(cap.get(cv2.CAP_PROP_FPS)) if self._is_file else 0.0
        period = 1.0 / fps if self._is_file and opts.realtime and fps > 0 else 0.0
        seq = first_seq
        next_due = time.monotonic()
        try:
            while not stop.is_set():
                ok, image = cap.read()
                if not ok or image is None:
                    if self._is_file and opts.loop and seq > first_seq:
                        cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                        continue
                    post(_END if self._is_file else StreamError(f"{self.name}: read failed"))
                    return
                if period > 0:
                    next_due += period
                    delay = next_due - time.monotonic()
                    if delay > 0:
                        stop.wait(delay)
                    else:
                        next_due = time.monotonic()  # behind: do not try to catch up
                frame = Frame(np.asarray(image, np.uint8), seq, time.monotonic())
                seq += 1
                if not post(frame):
                    return
        except cv2.error as e:
            post(StreamError(f"{self.name}: {e}"))
        finally:
            cap.release()


class MjpegSource(StreamSource):
    """MJPEG over HTTP with our reader: the stub's stream keeps its ``X-Frame-Seq``,
    ``X-Capture-Monotonic-S`` stamps and ``X-Truth``; any MJPEG camera works too."""

    def __init__(self, url: str, options: SourceOptions | None = None) -> None:
        super().__init__(url, options)
        self.url = url

    async def _session(self) -> AsyncGenerator[Frame | None, None]:
        try:
            conn = await MjpegConnection.open(self.url, self.options.open_timeout_s)
        except StreamError as e:
            raise SourceOpenError(str(e)) from e
        # The source times stalls itself; the reader's own timeout is only a backstop, and
        # must not expire together with the source's (two timeouts cancelling one task at
        # once leave a stray cancellation behind).
        conn.timeout_s = 2 * self.options.stall_timeout_s + 1.0
        conn.arrival_seq = self.next_seq  # for cameras without X-Frame-Seq
        try:
            yield None
            while True:
                yield await conn.read()
        finally:
            conn.close()


def _ffmpeg(target: str, opts: SourceOptions) -> Opener:
    ms = round(opts.open_timeout_s * 1000)
    read_ms = round(opts.stall_timeout_s * 1000)
    params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, read_ms]
    return lambda: cv2.VideoCapture(target, cv2.CAP_FFMPEG, params)


def device_source(spec: str | int, opts: SourceOptions) -> CaptureSource:
    """A camera device: an index (``0``) or a V4L2 path (``/dev/video0``)."""
    text = str(spec)
    params: list[int] = []
    if opts.width_px:
        params += [cv2.CAP_PROP_FRAME_WIDTH, opts.width_px]
    if opts.height_px:
        params += [cv2.CAP_PROP_FRAME_HEIGHT, opts.height_px]
    if text.isdigit():
        index = int(text)
        return CaptureSource(
            f"device {index}", lambda: cv2.VideoCapture(index, cv2.CAP_ANY, params), opts
        )
    if not Path(text).exists():
        raise SourceOpenError(f"device {text}: no such device")
    return CaptureSource(
        f"device {text}", lambda: cv2.VideoCapture(text, cv2.CAP_V4L2, params), opts
    )


def file_source(path: str | Path, opts: SourceOptions) -> CaptureSource:
    p = Path(path)
    if not p.is_file():
        raise SourceOpenError(f"file {p}: no such file")
    return CaptureSource(f"file {p}", _ffmpeg(str(p), opts), opts, is_file=True)


def url_source(url: str, opts: SourceOptions) -> CaptureSource:
    """RTSP, HTTP (or any URL FFmpeg reads), through OpenCV's FFmpeg backend."""
    return CaptureSource(f"url {url}", _ffmpeg(url, opts), opts)


def gstreamer_source(pipeline: str, opts: SourceOptions) -> CaptureSource:
    if not has_gstreamer():
        raise SourceOpenError(
            f"gstreamer {pipeline!r}: this OpenCV ({cv2.__version__}) was built without "
            "GStreamer (cv2.getBuildInformation()); use a device, a URL or a file instead"
        )
    return CaptureSource(
        f"gstreamer {pipeline}", lambda: cv2.VideoCapture(pipeline, cv2.CAP_GSTREAMER), opts
    )
