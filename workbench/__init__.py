"""The drape workbench: command line, viser GUI and the scan-session runner."""

__version__ = "0.1.0"
