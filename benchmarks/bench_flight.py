"""One full landing of ``flightapp land`` against the stub: latency, control rate, CPU.

Starts ``python -m sitl_stub`` with its rendered camera (a free UDP port, never 14540/14550, a
system id of its own, its own session) and ``python -m flightapp land --config
configs/boat.yaml`` against it, as a user would, and measures from the app's flight log and
``/proc``:

1. frame-to-setpoint latency: from a frame's capture stamp (the stub's ``X-Capture-Monotonic-S``,
   CLOCK_MONOTONIC on this host) to the return of the setpoint send computed from that frame's
   detection, on the first tick that uses it (``sent_t - det_capture_t`` in ``ticks.jsonl``);
   also its parts: capture → the tick that used it began (``loop_t``; transport, decoding,
   waiting for the tick) and that tick's own work (detector, supervisor, send:
   ``sent_t - loop_t``); and ``det_age_s`` on every tick (how old the detection steered on was);
2. the control rate and its jitter: intervals between successive control-loop iterations
   (``loop_t``) and between successive setpoint sends, in offboard;
3. the app's CPU: utime + stime of the flightapp process (all its threads, MAVSDK's included)
   from /proc/PID/stat, in 1 s windows from offboard to touchdown, and over that whole span; the
   stub's too, and the rest of the host's from /proc/stat, for context (the machine is shared).

Both processes are ended by their handles on the way out (SIGINT for the app, then SIGKILL;
SIGTERM for the stub, then SIGKILL), also on an error or Ctrl-C. Run::

    .venv/bin/python benchmarks/bench_flight.py [--quick]

Default: the product config as it is (take-off to 10 m, 0.3 m/s descent) against the stub's
default scenario (static boat 6.7 m from home), about 70 s. ``--quick``: 6 m, 0.5 m/s, the boat
3.6 m from home (the flight tests' settings), about 35 s. Prints median / p99 / max / n.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from sitl_stub.ports import free_udp_port

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "configs" / "boat.yaml"
START_TIMEOUT_S = 20.0
FLIGHT_TIMEOUT_S = 300.0
STUB_TIME_LIMIT_S = 600.0
"""Backstop: a stub orphaned by a SIGKILLed benchmark ends itself after this."""
CLK_TCK = os.sysconf("SC_CLK_TCK")
OFFBOARD_PHASES = frozenset({"acquire", "track", "touchdown"})
FINAL_DESCENT_HEIGHT_M = 1.5
"""configs/boat.yaml's safety.final_descent_height_m."""
QUICK_APP = {
    "mission.takeoff_alt_m": "6",
    "safety.search_altitude_m": "6",
    "mission.descent_rate_m_s": "0.5",
}
QUICK_STUB = {"boat.north_m": "3", "boat.east_m": "2"}


def cpu_ticks(pid: int) -> int:
    """utime + stime of all of a process's threads, in clock ticks."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # fields 14 and 15 of proc(5)


def host_jiffies() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs from /proc/stat."""
    with open("/proc/stat") as f:
        cols = [int(c) for c in f.readline().split()[1:]]
    idle = cols[3] + cols[4]
    total = sum(cols[:8])
    return total - idle, total


@dataclass
class CpuWindow:
    t0_s: float
    t_s: float
    """Start and end (this host's CLOCK_MONOTONIC)."""
    app_pct: float
    stub_pct: float
    others_pct: float
    """The rest of the host, % of one core (tick-sampled: a few points either way)."""


@dataclass
class CpuSampler:
    """Samples both processes every ``period_s`` in a thread until stopped."""

    app_pid: int
    stub_pid: int
    period_s: float = 1.0
    windows: list[CpuWindow] = field(default_factory=list)
    marks: list[tuple[float, int, int, int, int]] = field(default_factory=list)
    """(monotonic, app ticks, stub ticks, host busy, host total) at every sample."""
    _stop: threading.Event = field(default_factory=threading.Event)

    def _mark(self) -> tuple[float, int, int, int, int] | None:
        try:
            busy, total = host_jiffies()
            return (
                time.monotonic(),
                cpu_ticks(self.app_pid),
                cpu_ticks(self.stub_pid),
                busy,
                total,
            )
        except (OSError, ValueError, IndexError):
            return None  # a process has ended

    def run(self) -> None:
        prev = self._mark()
        while prev is not None and not self._stop.wait(self.period_s):
            cur = self._mark()
            if cur is None:
                break
            self.marks.append(cur)
            dt = cur[0] - prev[0]
            app = 100.0 * (cur[1] - prev[1]) / CLK_TCK / dt
            stub = 100.0 * (cur[2] - prev[2]) / CLK_TCK / dt
            ncpu = os.cpu_count() or 1
            host = 100.0 * ncpu * (cur[3] - prev[3]) / max(1, cur[4] - prev[4])
            self.windows.append(CpuWindow(prev[0], cur[0], app, stub, host - app - stub))
            prev = cur

    def stop(self) -> None:
        self._stop.set()


# -- processes ----------------------------------------------------------------------------------
def start_stub(workdir: Path, sets: dict[str, str]) -> tuple[subprocess.Popen[bytes], int, str]:
    port, sysid = free_udp_port(), 100 + os.getpid() % 150
    cmd = [
        sys.executable,
        "-m",
        "sitl_stub",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--camera-port",
        "0",
        "--sysid",
        str(sysid),
        "--outcome",
        str(workdir / "outcome.json"),
        "--time-limit-s",
        str(STUB_TIME_LIMIT_S),
    ]
    for key, value in sets.items():
        cmd += ["--set", f"{key}={value}"]
    stdout = workdir / "stub_stdout.txt"
    with stdout.open("wb") as out, (workdir / "stub.log").open("wb") as err:
        proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True
        )
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        for line in stdout.read_text(errors="replace").splitlines():
            if line.startswith("sitl_stub ready"):
                return proc, port, line.rsplit("camera=", 1)[1].strip()
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    stop_stub(proc)
    raise RuntimeError(f"the stub did not start:\n{(workdir / 'stub.log').read_text()[-3000:]}")


def stop_stub(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


def stop_app(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)  # the app's own safe state
        try:
            proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


def start_app(work: Path, sets: dict[str, str]) -> subprocess.Popen[bytes]:
    """``flightapp land`` on configs/boat.yaml with these ``--set``s, its output to app.txt."""
    cmd = [sys.executable, "-m", "flightapp", "land", "--config", str(CONFIG)]
    for key, value in sets.items():
        cmd += ["--set", f"{key}={value}"]
    print("# " + " ".join(cmd[1:]))
    with (work / "app.txt").open("wb") as out:
        return subprocess.Popen(
            cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )


def watch_phases(app: subprocess.Popen[bytes], work: Path, seen: dict[str, float]) -> int:
    """Waits for the app to exit (at most ``FLIGHT_TIMEOUT_S``) and returns its exit code.

    Meanwhile puts in ``seen`` when each phase began, on this clock, from the app's event log as
    it is written (polled every 0.1 s): the CPU windows between offboard and the touchdown are
    the flight's.
    """
    deadline = time.monotonic() + FLIGHT_TIMEOUT_S
    while app.poll() is None:
        if time.monotonic() > deadline:
            raise RuntimeError(f"no landing within {FLIGHT_TIMEOUT_S:g} s")
        for path in (work / "flights").glob("*/events.jsonl"):
            for line in path.read_text().splitlines():
                with contextlib.suppress(json.JSONDecodeError):
                    e = json.loads(line)
                    if e.get("kind") == "phase":
                        seen.setdefault(e["to"], time.monotonic())
        time.sleep(0.1)
    return app.returncode


def snapshot(proc: subprocess.Popen[bytes], path: Path) -> dict[str, Any]:
    path.unlink(missing_ok=True)
    proc.send_signal(signal.SIGUSR1)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError, json.JSONDecodeError):
            return dict(json.loads(path.read_text()))
        time.sleep(0.01)
    raise RuntimeError("no outcome from the stub")


# -- statistics ------------------------------------------------------------------------------------
def pct(values: list[float], q: float) -> float:
    """The q-th percentile, nearest rank (p99 of 100 values is the 99th smallest)."""
    s = sorted(values)
    return s[max(0, min(len(s) - 1, math.ceil(q / 100.0 * len(s)) - 1))]


@dataclass
class Row:
    what: str
    values: list[float]
    unit: str = "ms"
    scale: float = 1000.0

    def cells(self) -> list[str]:
        v = [x * self.scale for x in self.values]
        if not v:
            return [self.what, "–", "–", "–", "0"]
        fmt = "{:.1f}" if self.unit in ("ms", "%") else "{:.2f}"
        return [
            self.what,
            fmt.format(statistics.median(v)) + f" {self.unit}",
            fmt.format(pct(v, 99)) + f" {self.unit}",
            fmt.format(max(v)) + f" {self.unit}",
            str(len(v)),
        ]


def print_table(rows: list[Row]) -> None:
    print("| quantity | median | p99 | max | n |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print("| " + " | ".join(r.cells()) + " |")


def analyse(ticks: list[dict[str, Any]]) -> tuple[list[Row], dict[str, Any]]:
    flying = [t for t in ticks if t["phase"] in OFFBOARD_PHASES]
    latency, to_tick, work = [], [], []
    seen: set[int] = set()
    for t in flying:
        seq, cap, sent = t.get("det_seq"), t.get("det_capture_t"), t.get("sent_t")
        if seq is None or cap is None or sent is None or seq in seen:
            continue
        seen.add(seq)
        latency.append(sent - cap)
        to_tick.append(t["loop_t"] - cap)
        work.append(sent - t["loop_t"])
    # Above the final descent: below it the detector loses the boat by design (blind descent).
    ages = [
        t["det_age_s"]
        for t in flying
        if t.get("det_age_s") is not None
        and t["phase"] == "track"
        and (t.get("height_m") or 0.0) > FINAL_DESCENT_HEIGHT_M
    ]
    loops = [t["loop_t"] for t in flying]
    intervals = [b - a for a, b in itertools.pairwise(loops)]
    sends = [t["sent_t"] for t in flying if t.get("sent_t") is not None]
    send_iv = [b - a for a, b in itertools.pairwise(sends)]
    period = statistics.median(intervals) if intervals else math.nan
    rows = [
        Row("frame capture → setpoint sent (first tick using the frame)", latency),
        Row("  capture → that tick begins (transport, decode, wait)", to_tick),
        Row("  that tick: detector + supervisor + send", work),
        Row("detection age at each tracking tick above 1.5 m (`det_age_s`)", ages),
        Row("control-loop interval (`loop_t`)", intervals),
        Row("setpoint-send interval (`sent_t`)", send_iv),
        Row("|loop interval − 50 ms| (jitter)", [abs(i - 0.05) for i in intervals]),
    ]
    span = (loops[-1] - loops[0]) if len(loops) > 1 else math.nan
    extra = {
        "ticks_in_offboard": len(flying),
        "frames_steered_on": len(latency),
        "span_s": span,
        "rate_hz_overall": (len(loops) - 1) / span if span and span > 0 else math.nan,
        "rate_hz_median": 1.0 / period if period else math.nan,
        "interval_stdev_ms": 1000 * statistics.pstdev(intervals) if intervals else math.nan,
        "late_ticks_over_75ms": sum(i > 0.075 for i in intervals),
    }
    return rows, extra


# -- the flight ------------------------------------------------------------------------------
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 m, 0.5 m/s, the boat close")
    ap.add_argument("--keep", type=Path, help="keep the flight's files in this directory")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an app config override (flightapp land --set), e.g. controller.kind=track",
    )
    args = ap.parse_args()
    overrides = dict(item.split("=", 1) for item in args.set if "=" in item)
    if len(overrides) != len(args.set):
        ap.error("--set takes KEY=VALUE")
    app_sets = {"log.plots": "false", **(QUICK_APP if args.quick else {}), **overrides}
    # The vehicle as `flightapp check --fix` leaves it (PX4's default 0 is refused).
    stub_sets = {"params.COM_OBL_RC_ACT": "5", **(QUICK_STUB if args.quick else {})}
    tmp = tempfile.TemporaryDirectory(prefix="bench_flight_")
    work = args.keep or Path(tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    print(
        f"# bench_flight {time.strftime('%Y-%m-%d %H:%M:%S %Z')} on {platform.node()}: "
        f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}, mavsdk {metadata.version('mavsdk')}; "
        f"load average {load0[0]:.2f}; app --set {json.dumps(app_sets)}"
    )
    stub, port, camera = start_stub(work, stub_sets)
    app: subprocess.Popen[bytes] | None = None
    sampler: CpuSampler | None = None
    try:
        sets = {
            "vehicle.url": f"udpin://127.0.0.1:{port}",
            "camera.source": camera,
            "log.dir": str(work / "flights"),
            **app_sets,
        }
        app = start_app(work, sets)
        sampler = CpuSampler(app.pid, stub.pid)
        thread = threading.Thread(target=sampler.run, daemon=True)
        thread.start()
        seen: dict[str, float] = {}
        code = watch_phases(app, work, seen)
        sampler.stop()
        thread.join()
        outcome = snapshot(stub, work / "outcome.json")
    finally:
        if sampler is not None:
            sampler.stop()
        if app is not None:
            stop_app(app)
        stop_stub(stub)
    flight = sorted((work / "flights").glob("*"))[0]
    ticks = [json.loads(x) for x in (flight / "ticks.jsonl").read_text().splitlines() if x]
    events = [json.loads(x) for x in (flight / "events.jsonl").read_text().splitlines() if x]
    rows, extra = analyse(ticks)

    # CPU from offboard (the acquire phase) to touchdown: the 1 s windows wholly inside.
    t_of = {e["to"]: e["t"] for e in events if e["kind"] == "phase"}
    start = seen.get("acquire", math.inf)
    end = seen.get("touchdown", seen.get("disarmed", seen.get("aborted", -math.inf)))
    windows = sampler.windows if sampler else []
    during = [w for w in windows if start <= w.t0_s and w.t_s <= end]
    rows_cpu = [
        Row("flightapp CPU, 1 s windows in offboard", [w.app_pct for w in during], "%", 1.0),
        Row("  stub CPU (context)", [w.stub_pct for w in during], "%", 1.0),
        Row("  rest of the host (context)", [w.others_pct for w in during], "%", 1.0),
    ]
    total_app = (
        100.0
        * (sampler.marks[-1][1] - sampler.marks[0][1])
        / CLK_TCK
        / (sampler.marks[-1][0] - sampler.marks[0][0])
        if sampler and len(sampler.marks) > 1
        else math.nan
    )
    load1 = os.getloadavg()
    ft = outcome.get("final_touchdown") or {}
    print(
        f"# exit {code}; stub outcome {outcome['outcome']}, touchdown error "
        f"{ft.get('error_m', math.nan):.3f} m, armed {outcome['armed']}; "
        f"phases at {json.dumps(t_of)}; load average {load1[0]:.2f} at the end"
    )
    print_table(rows + rows_cpu)
    print(
        f"\ncontrol rate: {extra['rate_hz_overall']:.2f} Hz overall "
        f"({extra['ticks_in_offboard']} ticks over {extra['span_s']:.1f} s in offboard), "
        f"{extra['rate_hz_median']:.2f} Hz from the median interval; interval stdev "
        f"{extra['interval_stdev_ms']:.2f} ms; {extra['late_ticks_over_75ms']} intervals > 75 ms; "
        f"{extra['frames_steered_on']} frames steered on.\n"
        f"flightapp CPU over the whole run (connect to exit): {total_app:.1f} % of one core."
    )
    if args.keep is None:
        tmp.cleanup()
    return 0 if code == 0 and outcome["outcome"] == "touchdown_deck" else 1


if __name__ == "__main__":
    sys.exit(main())
