"""The flightapp command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from flightapp import __version__
from flightapp.cli import main


def test_version_is_printed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_sim_hands_its_options_to_the_stub_which_names_a_bad_key(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["sim", "--no-camera", "--set", "wind.speed_m_s=-3"]) == 2
    assert "wind.speed_m_s" in capsys.readouterr().err


def test_an_unknown_command_is_a_usage_error() -> None:
    with pytest.raises(SystemExit) as e:
        main(["fly-to-the-moon"])
    assert e.value.code == 2


def test_python_dash_m_flightapp_runs_the_same_cli() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "flightapp", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert out.stdout.strip() == f"flightapp {__version__}"


def test_flying_does_not_import_torch_or_the_simulator() -> None:
    """The companion computer installs only the runtime dependencies (README, "Install on a
    companion computer")."""
    code = (
        "import sys, flightapp.cli, flightapp.app, flightapp.mission, flightapp.vehicle\n"
        "flightapp.cli.build_parser()\n"
        "bad = [m for m in ('torch', 'stable_baselines3', 'gymnasium', 'pymavlink', 'sitl_stub')"
        " if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_land_with_a_bad_config_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("mission:\n  control_rate_hz: 5\n")
    assert main(["land", "--config", str(bad)]) == 2
    assert "mission.control_rate_hz" in capsys.readouterr().err


def run_script(script: str, timeout_s: float) -> tuple[subprocess.Popen[str], str, str]:
    """``python -c script``, ended by its handle if it outlives ``timeout_s``."""
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, out, err


def test_a_signal_after_the_flight_does_not_replace_its_exit_code() -> None:
    """After ``asyncio.run`` the loop's signal handlers are gone; a late SIGTERM is noted and
    a second one exits at once with the flight's own code, never -15 (flightapp/cli.py)."""
    script = (
        "import os, signal, sys, time\n"
        "from flightapp.cli import hold_late_signals\n"
        "hold_late_signals(3)\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "time.sleep(0.2)\n"
        "print('alive after the first', flush=True)\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "time.sleep(5)\n"
        "print('not reached', flush=True)\n"
    )
    proc, out, err = run_script(script, timeout_s=60)
    assert proc.returncode == 3, (proc.returncode, err)
    assert out.splitlines() == ["alive after the first"]
    assert err.count("after the flight: exiting (3)") == 2


def test_after_a_flight_the_command_ends_at_once_with_the_flights_code() -> None:
    """``flightapp`` (``cli.entry``) ends the process with ``os._exit`` after a flight: no
    finalisation, in which the default signal actions are back and a SIGTERM gave -15 after the
    summary (fault campaign 2026-12-24, flight 92). A thread still running at the end (as
    MAVSDK's native ones) would otherwise hold the exit for its 30 s."""
    script = (
        "import threading, time\n"
        "from flightapp import cli\n"
        "def flight(argv=None):\n"
        "    threading.Thread(target=time.sleep, args=(30,)).start()\n"
        "    cli.hold_late_signals(3)\n"
        "    print('summary', flush=False)\n"
        "    return 3\n"
        "cli.main = flight\n"
        "cli.entry()\n"
    )
    proc, out, err = run_script(script, timeout_s=20)
    assert proc.returncode == 3, (proc.returncode, err)
    assert out.splitlines() == ["summary"], "stdout is flushed before the exit"


def test_without_a_flight_the_command_exits_normally() -> None:
    """``train``, ``replay``, a refused config: Python's own exit, atexit handlers included."""
    script = (
        "import atexit\n"
        "from flightapp import cli\n"
        "atexit.register(print, 'atexit ran')\n"
        "cli.main = lambda argv=None: 2\n"
        "cli.entry()\n"
    )
    proc, out, _ = run_script(script, timeout_s=60)
    assert proc.returncode == 2
    assert out.splitlines() == ["atexit ran"]
