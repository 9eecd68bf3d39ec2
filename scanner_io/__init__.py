"""Everything between the scanner hardware and a measured drape: I/O, imaging, sections, Fourier series,
surface and drape metrics. Pure functions on numpy arrays where possible."""
