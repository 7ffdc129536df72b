"""The flightapp command line."""

from __future__ import annotations

import subprocess
import sys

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
