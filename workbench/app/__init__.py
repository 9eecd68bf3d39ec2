"""The browser workbench (``workbench serve``), built on viser.

Modules: ``server`` (the app: wires controller events to the views), ``panels`` (control panel),
``scene`` (3D: measured and simulated drapes side by side), ``images`` (camera and calibration mosaics),
``plots`` (uPlot charts), ``adapters`` / ``rig`` / ``simulation`` (GUI-free glue to scanner_io, sim and the
scan runner). Importing this package does not import viser; only ``server`` and its views do.
"""
