"""Virtual fitting (issue #9): a garment cut from flat patterns, sewn, placed on a parametric mannequin
and settled with the fitted cloth parameters (docs/tryon.md).

- ``sim.tryon.body``: ``BodyMeasurements`` -> ``Body`` (a smooth closed triangle mesh, the collision body)
- ``sim.tryon.patterns``: flat pattern pieces (circular skirt, A-line skirt, shift dress), triangulated by rows
- ``sim.tryon.garment``: pattern -> sewn, placed triangle mesh (``Garment``) with held (waistband or shoulder
  seam) vertices and the hem loop
- ``sim.tryon.kernels``: every Warp kernel of the try-on, in one module
- ``sim.tryon.model``: the constant simulation data (edges, bending stencils, masses, time step)
- ``sim.tryon.settle``: the solver (``settle``): XPBD membrane, triangle strain limiting, linear isometric
  bending, body and self contact
- ``sim.tryon.metrics``: penetration depth, principal-stretch strain per triangle (and per edge), hem
  circumference and node count

Like the drape solver, the core (body, patterns, garment, kernels, model, settle) needs only numpy and warp.
"""
