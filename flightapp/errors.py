"""The one exception tree of flightapp. Every wait has a timeout and raises one of these.

::

    FlightappError
     ├── ConfigError            bad configuration (exit code 2, nothing armed)
     ├── PreflightError         a check before arming failed (nothing armed)
     ├── VehicleError           the autopilot link or a command
     │    ├── ConnectTimeout    no autopilot found in time
     │    ├── CommandFailed     a command was denied, failed or timed out
     │    └── WaitTimeout       a condition (mode, altitude, health, disarmed) did not come in time
     ├── CameraError           the camera could not be opened or stopped delivering
     └── ModelError            the policy model is missing, corrupt or does not match
          └── ModelOutputError  the model answered with a non-finite or out-of-range command
"""

from __future__ import annotations


class FlightappError(Exception):
    """Base of every error flightapp raises on purpose."""


class ConfigError(FlightappError):
    """The configuration is invalid; the message names the key, the value and what was expected."""


class PreflightError(FlightappError):
    """A preflight check failed; the vehicle was not armed."""


class VehicleError(FlightappError):
    """Something between flightapp and the autopilot went wrong."""


class ConnectTimeout(VehicleError):
    """No autopilot was discovered on the connection in time."""


class CommandFailed(VehicleError):
    """The autopilot denied or did not acknowledge a command."""


class WaitTimeout(VehicleError):
    """A condition we waited for did not become true in time."""


class CameraError(FlightappError):
    """The camera could not be opened or stopped delivering frames."""


class ModelError(FlightappError):
    """The policy model cannot be used (missing, corrupt, or built for other inputs)."""


class ModelOutputError(ModelError):
    """The model's output is not a finite velocity within its scale (an input to the
    supervisor's NaN guard, not a crash)."""
