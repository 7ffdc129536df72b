"""``python -m flightapp`` is the ``flightapp`` command."""

from flightapp.cli import entry

entry()
