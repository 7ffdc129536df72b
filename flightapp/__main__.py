"""``python -m flightapp`` is the ``flightapp`` command."""

from flightapp.cli import main

raise SystemExit(main())
