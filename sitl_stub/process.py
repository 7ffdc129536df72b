"""Start ``python -m sitl_stub`` as a child process, read its ground truth, end it by its handle.

One launcher for the tests (``tests/stubproc.py``), the benchmarks and the fault campaign::

    stub = start_stub(workdir, camera=True, sets={"boat.north_m": "3"})
    try:
        ...  # MAVSDK on udpin://127.0.0.1:{stub.port}, the camera at stub.camera_url
        snap = stub.snapshot()  # the outcome record now (SIGUSR1)
        stub.post_fault({"kind": "camera_blackout", "duration_s": 4})
    finally:
        stub.stop()  # SIGTERM, wait, SIGKILL; reads the final outcome record

Each stub gets a free UDP port (never 14540/14550: another vehicle on the host could be there and
MAVSDK would merge it into our System) and a system id no other stub of this process, or of
another pytest-xdist worker of the same run, uses (``next_sysid``). The stub sends to the port
(``udpout``); the app listens on it (``udpin://``).
Its stdout (the ready line), stderr log, outcome record and event log go to ``workdir``.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl_stub.ports import free_udp_port

START_TIMEOUT_S = 15.0
SNAPSHOT_TIMEOUT_S = 5.0
STOP_TIMEOUT_S = 5.0
READY_PREFIX = "sitl_stub ready"

SYSID_COUNT = 240
"""System ids handed out: 2..241 (``next_sysid``)."""


def sysid_sequence(env: dict[str, str], pid: int) -> itertools.count[int]:
    """This process's ids. Under pytest-xdist (``PYTEST_XDIST_WORKER=gwK`` of
    ``PYTEST_XDIST_WORKER_COUNT=W``) worker K takes every W-th id from K, so the workers of one
    run never share an id while each has fewer than 240 / W stubs (``make test`` runs them in
    parallel); otherwise the sequence starts at an id drawn from the process id."""
    worker, count = env.get("PYTEST_XDIST_WORKER", ""), env.get("PYTEST_XDIST_WORKER_COUNT", "")
    if worker.startswith("gw") and worker[2:].isdigit() and count.isdigit() and int(count) > 0:
        return itertools.count(int(worker[2:]) % SYSID_COUNT, int(count))
    return itertools.count(pid % 200)


_sysids = sysid_sequence(dict(os.environ), os.getpid())


class StubError(RuntimeError):
    """The stub did not start, answer or stop as it should; the message carries its log."""


def next_sysid() -> int:
    """1..255 are valid; 1 (every PX4's default) and 245/255 (ground stations) are avoided."""
    return 2 + next(_sysids) % SYSID_COUNT


@dataclass
class StubProcess:
    proc: subprocess.Popen[bytes]
    port: int
    sysid: int
    workdir: Path
    ready_line: str = ""
    final_outcome: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def outcome_path(self) -> Path:
        return self.workdir / "outcome.json"

    @property
    def log_path(self) -> Path:
        return self.workdir / "stub.log"

    @property
    def events_path(self) -> Path:
        return self.workdir / "events.jsonl"

    @property
    def ready_fields(self) -> dict[str, str]:
        """``mavlink=...``, ``sysid=...``, ``local=...``, ``camera=...`` from the ready line."""
        words = self.ready_line.split()[2:]
        return dict(w.split("=", 1) for w in words if "=" in w)

    @property
    def local_port(self) -> int:
        """The UDP port of the stub's own MAVLink socket (where the app's messages arrive)."""
        return int(self.ready_fields["local"])

    @property
    def camera_url(self) -> str | None:
        """The MJPEG stream (``http://127.0.0.1:PORT/stream``), or None without a camera."""
        url = self.ready_fields.get("camera", "off")
        return None if url == "off" else url

    def post_fault(self, fault: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
        """``POST /fault`` to the camera server: the fault is applied at once (``at_s`` is
        ignored). Returns the fault as the stub accepted it."""
        url = self.camera_url
        if url is None:
            raise StubError("post_fault needs a stub started with camera=True")
        body = json.dumps({"at_s": 0.0, **fault}).encode()
        req = urllib.request.Request(
            url.rsplit("/", 1)[0] + "/fault",
            data=body,
            headers={"Content-Type": "application/json"},
            method="POST",
        )
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            return dict(json.loads(resp.read()))

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def snapshot(self, timeout_s: float = SNAPSHOT_TIMEOUT_S) -> dict[str, Any]:
        """The stub's ground truth now: it writes its outcome record on SIGUSR1 (atomically, so
        a file that exists is complete)."""
        self.outcome_path.unlink(missing_ok=True)
        self.proc.send_signal(signal.SIGUSR1)
        deadline = time.monotonic() + timeout_s
        while not self.outcome_path.exists():
            if self.proc.poll() is not None:
                raise StubError(f"stub exited ({self.proc.returncode}):\n{self.log_text()}")
            if time.monotonic() > deadline:
                raise StubError(f"no outcome within {timeout_s} s of SIGUSR1")
            time.sleep(0.005)
        return dict(json.loads(self.outcome_path.read_text()))

    def events(self) -> list[dict[str, Any]]:
        if not self.events_path.exists():
            return []
        return [json.loads(line) for line in self.events_path.read_text().splitlines() if line]

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int:
        """SIGTERM, wait, SIGKILL if it hangs; returns the exit code. Reads the final outcome."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        if self.outcome_path.exists():
            self.final_outcome = json.loads(self.outcome_path.read_text())
        return self.proc.returncode


def stub_command(
    workdir: Path,
    port: int,
    sysid: int,
    *extra: str,
    warmup_s: float = 0.2,
    sets: dict[str, str] | None = None,
    camera: bool = False,
    log_level: str = "DEBUG",
    log_json: bool = True,
    autopilot: str | None = None,
) -> list[str]:
    """The command line ``start_stub`` runs (``extra`` last: a repeated option wins).
    ``autopilot``: ``--autopilot`` (px4, ardupilot); None: the scenario's (default px4)."""
    camera_args = ["--camera-port", "0"] if camera else ["--no-camera"]
    cmd = [
        sys.executable,
        "-m",
        "sitl_stub",
        *camera_args,
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--sysid",
        str(sysid),
        "--warmup-s",
        str(warmup_s),
        "--outcome",
        str(workdir / "outcome.json"),
        "--log-level",
        log_level,
    ]
    if log_json:
        cmd += ["--log-json", str(workdir / "events.jsonl")]
    if autopilot is not None:
        cmd += ["--autopilot", autopilot]
    for key, value in (sets or {}).items():
        cmd += ["--set", f"{key}={value}"]
    return cmd + list(extra)


def start_stub(
    workdir: Path,
    *extra: str,
    warmup_s: float = 0.2,
    sets: dict[str, str] | None = None,
    camera: bool = False,
    port: int | None = None,
    sysid: int | None = None,
    log_level: str = "DEBUG",
    log_json: bool = True,
    cwd: Path | None = None,
    new_session: bool = False,
    start_timeout_s: float = START_TIMEOUT_S,
    env: dict[str, str] | None = None,
    autopilot: str | None = None,
) -> StubProcess:
    """Start a stub and wait for its ready line. ``camera=False`` (the default): no rendering
    and no camera server; ``camera=True``: the rendered camera on a free port (``camera_url``).
    ``port``/``sysid``: default a free UDP port and ``next_sysid()``. ``new_session``: its own
    session, so a Ctrl-C at the terminal reaches only its parent (which then stops it).
    ``autopilot``: ``"ardupilot"`` for the ArduCopter flavour (default: the scenario's, px4)."""
    workdir.mkdir(parents=True, exist_ok=True)
    port = free_udp_port() if port is None else port
    sysid = next_sysid() if sysid is None else sysid
    cmd = stub_command(
        workdir,
        port,
        sysid,
        *extra,
        warmup_s=warmup_s,
        sets=sets,
        camera=camera,
        log_level=log_level,
        log_json=log_json,
        autopilot=autopilot,
    )
    out = (workdir / "stdout.txt").open("wb")
    err = (workdir / "stub.log").open("wb")
    try:
        proc = subprocess.Popen(
            cmd,
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
            cwd=cwd,
            start_new_session=new_session,
            env=env,
        )
    finally:
        out.close()
        err.close()
    stub = StubProcess(proc, port, sysid, workdir)
    try:
        stub.ready_line = wait_ready(stub, start_timeout_s)
    except BaseException:
        stub.stop()
        raise
    return stub


def wait_ready(stub: StubProcess, timeout_s: float = START_TIMEOUT_S) -> str:
    """The ready line from the stub's stdout file; ``StubError`` if it exits or times out."""
    stdout = stub.workdir / "stdout.txt"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = ready_line_in(stdout.read_text(errors="replace").splitlines())
        if line is not None:
            return line
        if stub.proc.poll() is not None:
            raise StubError(
                f"stub exited ({stub.proc.returncode}) before ready:\n{stub.log_text()}"
            )
        time.sleep(0.02)
    raise StubError(f"stub not ready within {timeout_s} s:\n{stub.log_text()}")


def ready_line_in(lines: Sequence[str]) -> str | None:
    return next((line for line in lines if line.startswith(READY_PREFIX)), None)
