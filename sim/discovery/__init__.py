"""Model-discrepancy discovery (issue 5): what the base simulation gets wrong, and which named cause explains it.

Modules, one job each:

* :mod:`sim.discovery.residuals`: per-level, per-harmonic residuals between measured and simulated Fourier
  levels, with phases relative to the declared warp axis (2nd harmonic) and the pedestal frame (1st);
* :mod:`sim.discovery.repeatability`: is a harmonic phase-locked across captures (Rayleigh test on the
  k-fold angle, Hotelling T² on the complex mean) or does it wander with the nodes;
* :mod:`sim.discovery.catalogue`: the named causes (DESIGN §5), their parameters and their ClothParams;
* :mod:`sim.discovery.response`: the extended model's response of the locked harmonics per cause,
  measured by simulation;
* :mod:`sim.discovery.select`: leave-one-capture-out comparison against capture-to-capture noise;
* :mod:`sim.discovery.synthetic`: synthetic measured sample sets that hide a cause (tests, confusion table);
* :mod:`sim.discovery.report`: the discover JSON's plots and HTML page.

See docs/discovery.md.
"""
