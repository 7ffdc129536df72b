"""The machinery every camera source shares: a reader task that runs sessions, times stalls,
reconnects with backoff and keeps only the newest frame (see ``sources`` for the states)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncGenerator
from types import TracebackType

from flightapp.vision.frames import Frame
from flightapp.vision.sources import (
    SourceEnded,
    SourceOpenError,
    SourceOptions,
    SourceStalled,
    SourceState,
    SourceStats,
)

log = logging.getLogger("flightapp.camera")


class StreamSource:
    """The shared machinery: a reader task running sessions with stall detection, reconnect
    with backoff, and a newest-frame slot. Subclasses give ``_session``."""

    def __init__(self, name: str, options: SourceOptions | None = None) -> None:
        self.name = name
        self.options = options or SourceOptions()
        self.stats = SourceStats()
        self._state = SourceState.OPENING
        self._latest: Frame | None = None
        self._seen_seq = -1
        self._last_seq = -1
        self._new = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._first: asyncio.Future[None] | None = None

    # -- the consumer's side ---------------------------------------------------------------
    @property
    def state(self) -> SourceState:
        return self._state

    def latest(self) -> Frame | None:
        frame = self._latest
        if frame is not None:
            self._seen_seq = max(self._seen_seq, frame.seq)
        return frame

    async def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        """The newest frame with a sequence number above ``seq``."""
        deadline = time.monotonic() + timeout_s
        while True:
            frame = self._latest
            if frame is not None and frame.seq > seq:
                self._seen_seq = max(self._seen_seq, frame.seq)
                return frame
            if self._state is SourceState.ENDED:
                raise SourceEnded(f"{self.name}: the source ended")
            if self._state is SourceState.CLOSED:
                raise SourceEnded(f"{self.name}: the source is closed")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SourceStalled(
                    f"{self.name}: no new frame for {timeout_s:.2f} s ({self._state.value})"
                )
            event = self._new
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(remaining):
                    await event.wait()

    # -- lifetime ----------------------------------------------------------------------------
    async def __aenter__(self) -> StreamSource:
        loop = asyncio.get_running_loop()
        self._first = loop.create_future()
        self._task = asyncio.create_task(self._run(), name=f"camera {self.name}")
        self._task.add_done_callback(self._reader_done)
        try:
            await asyncio.shield(self._first)
        except BaseException:
            await self._stop()
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._stop()

    def _reader_done(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            e = task.exception()
            self.stats.last_error = f"reader failed: {type(e).__name__}: {e}"
            log.error("camera %s: %s", self.name, self.stats.last_error)
            self._opened(SourceOpenError(f"{self.name}: {self.stats.last_error}"))
            self._set_state(SourceState.CLOSED)

    async def _stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(task)
        self._set_state(SourceState.CLOSED)

    # -- the reader ----------------------------------------------------------------------------
    def _session(self) -> AsyncGenerator[Frame | None, None]:
        """Open the source (raising ``SourceOpenError``), yield None once it is open, then its
        frames until it ends (return) or breaks (raise). Stalls are timed here, not there."""
        raise NotImplementedError

    @property
    def next_seq(self) -> int:
        """Where a session that numbers frames itself starts (numbers never go back)."""
        return self._last_seq + 1

    def _publish(self, frame: Frame) -> None:
        """Keep the newest frame. A frame whose number is not above the last one's is a replay
        (the stub serves its newest frame again to a new connection) and is dropped."""
        if frame.seq <= self._last_seq:
            return
        self._set_state(SourceState.STREAMING)
        if self._latest is not None and self._latest.seq > self._seen_seq:
            self.stats.dropped += 1
        self._last_seq = frame.seq
        self._latest = frame
        self.stats.frames += 1
        self._wake()

    def _wake(self) -> None:
        event, self._new = self._new, asyncio.Event()
        event.set()

    def _set_state(self, state: SourceState) -> None:
        if state is not self._state:
            log.info("camera %s: %s -> %s", self.name, self._state.value, state.value)
            self._state = state
            self._wake()  # waiters re-check the state

    def _opened(self, error: BaseException | None = None) -> None:
        if self._first is not None and not self._first.done():
            if error is None:
                self._first.set_result(None)
            else:
                self._first.set_exception(error)

    async def _one_session(self) -> bool:
        """Run one session; True if it ended normally (a file without looping)."""
        stall = self.options.stall_timeout_s
        frames = self._session()
        try:
            opened = False
            while True:
                # Opening has its own timeouts (OpenCV's, the socket's); this bounds it anyway.
                limit = stall if opened else self.options.open_timeout_s + stall
                # asyncio.timeout, not wait_for: wait_for (3.11) can swallow a cancellation
                # that arrives as the frame does, and the source would never stop.
                try:
                    async with asyncio.timeout(limit):
                        item = await anext(frames)
                except StopAsyncIteration:
                    return True
                except TimeoutError as e:
                    raise SourceStalled(f"{self.name}: no frame for {stall:.2f} s") from e
                if not opened:
                    opened = True
                    self._opened()
                if item is not None:
                    self._publish(item)
        finally:
            await frames.aclose()

    async def _run(self) -> None:
        delay = self.options.reconnect_initial_s
        while True:
            before = self.stats.frames
            try:
                if await self._one_session():
                    self._set_state(SourceState.ENDED)
                    return
            except asyncio.CancelledError:
                raise
            except SourceOpenError as e:
                self.stats.last_error = str(e)
                if self._first is not None and not self._first.done():
                    self._opened(e)
                    return
                log.warning("camera: %s; retrying in %.1f s", e, delay)
            except Exception as e:  # a stall or a broken stream: reconnect
                self.stats.last_error = f"{type(e).__name__}: {e}"
                if self._first is not None and not self._first.done():
                    self._opened(SourceOpenError(f"{self.name}: {e}"))
                    return
                self.stats.stalls += 1
                self._set_state(SourceState.STALLED)
                log.warning("camera: %s; reconnecting in %.1f s", e, delay)
            if self.stats.frames > before:
                delay = self.options.reconnect_initial_s
            self._set_state(SourceState.RECONNECTING)
            await asyncio.sleep(delay)
            delay = min(delay * 2, self.options.reconnect_max_s)
            self.stats.reconnects += 1
