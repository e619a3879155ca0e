"""sea-daemon: driver and force-control daemon for series elastic actuators over CAN."""

__version__ = "0.1.0"
