"""flightapp: land a multirotor on a boat with one downward camera."""

__version__ = "0.1.0"
