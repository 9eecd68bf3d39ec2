"""Cloth simulation (NVIDIA Warp mass-spring model), the expert database, fitting and discovery.

The drape simulator (docs/simulator.md), Newton-style split:

- ``sim.params``: ``ClothParams`` (SI units; base model plus the extension hooks)
- ``sim.builder``: grid cut to the sample -> ``Model`` (per-cloth parameter rows, rest/initial positions)
- ``sim.model`` / ``sim.state``: constant model data / positions and velocities (Warp arrays)
- ``sim.kernels``: every Warp kernel, in one module (compiled once per device, kernel-cached)
- ``sim.solver``: ``solve`` to static equilibrium (convergence test, instability detection)
- ``sim.mesh``: equilibrium grid -> triangle mesh whose boundary is the sample circle
- ``sim.drape``: ``simulate_drapes`` for a batch of parameter sets -> meshes + ``scanner_io.measure`` metrics
- ``sim.elastica``, ``sim.validate``, ``sim.newton_compare``: analytic reference, validation runs, Newton run

The solver core (params, builder, model, state, kernels, solver, mesh) needs only numpy and warp.
"""
