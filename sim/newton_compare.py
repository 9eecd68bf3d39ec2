"""The same Cusick drape in Newton's cloth solver (``newton`` package, SolverVBD), for the speed comparison
in ``workbench bench sim``. Optional: needs ``pip install newton``.

Same problem as sim/: the same nodes (grid cut to the disc, with our seeded perturbation), density,
clamp (at the pedestal radius like sim/'s default: the nodes that sim.builder.clamp_arrays holds,
r < R_c + h/2, here with zero mass; Newton has no sub-cell clamp weights), a cylinder pedestal of radius R_p
(Newton has no rounded edge), friction, and the same stopping rule (window-averaged max speed below
``speed_tol`` at two consecutive checks). Newton's cloth is a triangle membrane with dihedral-angle
bending, E = ½ ke L_e θ² per edge, so ke is not a rigidity: on this right-triangle grid a cylindrical bend
gives B ≈ 0.52 ke h (dihedral angle ≈ κ × centroid distance, summed over the edge families), and we set
ke = B / (0.52 h). The DC of both results is reported next to the timings, so the reader can judge how
equal the physics is.
"""

from __future__ import annotations

import time

import numpy as np

from sim.builder import DEFAULT_SPACING, build_drape_model
from sim.mesh import grid_mesh
from sim.params import ClothParams

BEND_FACTOR = 0.52  # B = BEND_FACTOR * ke * h for Newton's dihedral bending on this triangulation


def newton_drape(p: ClothParams, seed: int = 0, spacing: float = DEFAULT_SPACING, device: str = "cpu",
                 speed_tol: float = 1e-3, dt: float = 1.0 / 600, iterations: int = 10, check_every: int = 50,
                 max_steps: int = 20000) -> dict:
    import warp as wp

    import newton

    model0, init = build_drape_model([p], [seed], spacing=spacing)
    grid = model0.grid
    verts, faces = grid_mesh(grid, init, radius=None)  # the simulated nodes only
    r_rest = np.hypot(verts[:, 0], verts[:, 1])
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -p.gravity))
    builder.add_cloth_mesh(pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(), scale=1.0, vel=wp.vec3(0.0, 0.0, 0.0),
                           vertices=[wp.vec3(*v) for v in verts], indices=faces.reshape(-1).tolist(),
                           density=p.areal_density, tri_ke=p.stretch_stiffness, tri_ka=p.stretch_stiffness,
                           tri_kd=1e-3, edge_ke=p.bending_rigidity / (BEND_FACTOR * spacing), edge_kd=0.0,
                           particle_radius=1e-3)
    # the same held nodes as sim/ (builder.clamp_arrays): clamp at R_c (default the pedestal radius), a node
    # held when the inner part of its cell is clamped
    clamp_r = 0.5 * p.pedestal_diameter if p.clamp_radius is None else p.clamp_radius
    for i in np.flatnonzero(r_rest < clamp_r + 0.5 * spacing):
        builder.particle_mass[i] = 0.0
    height = 0.1
    builder.add_shape_cylinder(-1, xform=wp.transform(wp.vec3(0.0, 0.0, -height - 1e-3), wp.quat_identity()),
                               radius=0.5 * p.pedestal_diameter, half_height=height)
    builder.color(include_bending=True)
    model = builder.finalize(device=device)
    model.soft_contact_mu = p.friction
    solver = newton.solvers.SolverVBD(model=model, iterations=iterations)
    s0, s1 = model.state(), model.state()
    control = model.control()
    pipeline = newton.CollisionPipeline(model)
    contacts = pipeline.contacts()

    def steps(n):
        nonlocal s0, s1
        for _ in range(n):
            s0.clear_forces()
            pipeline.collide(s0, contacts)
            solver.step(s0, s1, control, contacts, dt)
            s0, s1 = s1, s0

    t_compile = time.perf_counter()
    steps(2)  # compile / load Newton's kernels
    wp.synchronize_device(device)
    compile_s = time.perf_counter() - t_compile
    s0, s1 = model.state(), model.state()
    prev = s0.particle_q.numpy().copy()
    quiet, done, t0 = 0, 0, time.perf_counter()
    converged = False
    while done < max_steps:
        steps(check_every)
        done += check_every
        q = s0.particle_q.numpy()
        if not np.isfinite(q).all():
            break
        speed = np.linalg.norm(q - prev, axis=1).max() / (check_every * dt)
        prev = q.copy()
        quiet = quiet + 1 if speed < speed_tol else 0
        if quiet >= 2:
            converged = True
            break
    seconds = time.perf_counter() - t0
    q = s0.particle_q.numpy().astype(np.float64)
    full = np.zeros((grid.ncell, 3))
    full[grid.active] = q
    v, f = grid_mesh(grid, full, 0.5 * p.sample_diameter)
    return {"solver": "newton.SolverVBD", "newton_version": newton.__version__, "steps": done, "dt": dt,
            "iterations": iterations, "converged": converged, "seconds": seconds, "compile_seconds": compile_s,
            "sim_time_s": done * dt, "particles": int(len(verts)), "vertices": v, "faces": f}
