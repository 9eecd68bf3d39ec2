"""Identity check of a change to the bend kernels: run it on two trees and compare the outputs.

    PYTHONPATH=TREE_A python benchmarks/bend_angle_identity.py A.npz [--drapes]
    PYTHONPATH=TREE_B python benchmarks/bend_angle_identity.py B.npz [--drapes]
    python benchmarks/bend_angle_identity.py --compare A.npz B.npz [--json OUT.json]

Writes (each tree with its own kernels):
- the bending forces of the perturbed, twisted 6 x 5 patch of tests/test_sim_physics_bend_energy.py (chord and angle
  forms), and of random 7 x 6 patches (random displacements of 0.05, 0.3 and 0.8 h: hinge angles up to 0.3, 1.9 and
  2.9 rad; seeds 0-2), through that tree's ``kernel_bend_forces``;
- the angle form's forces on a draped configuration (the chord form's 6 mm drape, c = 1.2 cm, cell shear, seed 0,
  after 600 steps: the same positions in both trees while the chord form is unchanged), with the drape model's clamp
  and hem weights, through one reference step at rest: bending alone and with the axial springs and cell shear;
- the positions after 600 steps of two 6 mm drapes (c = 1.2 cm, cell shear, seeds 0 and 1): the chord form and the
  angle form, on both step kernels;
- with ``--drapes``: DC, node count, steps and CPU seconds of the angle form's drapes at c = 1.2 and 3 cm, 6 mm,
  cell shear, seeds 0-2 (one drape per solve, reference kernel, to equilibrium).
``--compare`` prints, per array, the largest difference, that over the largest |value| of the first file, and
whether the two are bit-identical. Used for the angle form's element pass (docs/simulator.md, "The angle form's
element pass") against the two-pass form of commit 8f2a68a (and that one against the per-node form of 7b93853)."""

from __future__ import annotations

import json
import sys

import numpy as np

DRAPE_CASES = [(c, seed) for c in (0.012, 0.03) for seed in (0, 1, 2)]


def random_patch(amplitude: float, seed: int, h: float = 0.006) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = np.arange(7) * h
    pos = np.stack([*np.meshgrid(u, u[:6]), np.zeros((6, 7))], axis=-1)
    return pos + rng.normal(scale=amplitude * h, size=pos.shape)


def step_forces(model, positions: np.ndarray, membrane: bool) -> np.ndarray:
    """Net force on every node of ``model`` at ``positions`` (at rest, gravity and damping off; ``membrane=False``:
    springs and cell shear off too) from one reference step of this tree's kernels, f = m v_out / dt."""
    import warp as wp

    from sim import kernels as K
    from sim.solver import load_kernels
    from sim.state import State

    load_kernels("cpu")
    if model.mask_wp is None:
        model.upload()
    g, B = model.grid, model.n_cloths
    dim = B * g.ncell
    prm = model.prm.copy()
    prm[:, [K.P_G, K.P_DAMP]] = 0.0
    if not membrane:
        prm[:, [K.P_KS, K.P_KD, K.P_KC]] = 0.0
    prm_wp = wp.array(prm.astype(np.float32), dtype=wp.float32, device="cpu")
    a = State.from_numpy(positions.reshape(-1, 3), "cpu")
    b = State.like(a)
    stats = wp.zeros((B, K.NSTAT), dtype=wp.float32, device="cpu")
    if hasattr(K, "ANGLE_TERMS"):  # the element pass (this branch)
        terms = wp.zeros((K.ANGLE_TERMS, dim), dtype=wp.vec3, device="cpu")
        nodes = wp.array(np.flatnonzero(np.broadcast_to(g.active, (B, g.ncell))).astype(np.int32), dtype=wp.int32,
                         device="cpu")
        wp.launch(K.angle_terms_kernel, dim=len(nodes), device="cpu",
                  inputs=[nodes, a.x, model.mask_wp, prm_wp, model.clamp_wp, g.nx, g.ncell, terms])
        extra = [terms]
    else:  # the two-pass form (edge_kernel, angle_terms_kernel) of commit 8f2a68a
        pull = wp.zeros((dim, K.ANGLE_PULLS), dtype=wp.vec3, device="cpu")
        pullw = wp.zeros(dim, dtype=wp.vec3, device="cpu")
        edges = wp.zeros((dim, 2), dtype=wp.vec4, device="cpu")
        wp.launch(K.edge_kernel, dim=dim, device="cpu", inputs=[a.x, model.mask_wp, prm_wp, g.nx, g.ncell, edges])
        wp.launch(K.angle_terms_kernel, dim=dim, device="cpu",
                  inputs=[a.x, model.mask_wp, prm_wp, model.clamp_wp, g.nx, g.ncell, edges, pull, pullw])
        extra = [pull, pullw]
    wp.launch(K.step_kernel, dim=dim, device="cpu",
              inputs=[a.x, a.v, b.x, b.v, model.mask_wp, prm_wp, model.clamp_wp, g.nx, g.ny, g.ncell, float(g.icx),
                      float(g.icy), 0, stats, *extra])
    return b.v.numpy().astype(np.float64) * (prm[:, K.P_MASS] / prm[:, K.P_DT]).repeat(g.ncell)[:, None]


def outputs(drapes: bool = False) -> dict:
    from sim import bend_energy as be
    from sim.builder import build_drape_model
    from sim.drape import simulate_drapes
    from sim.params import ClothParams
    from sim.solver import quiet_warp, solve
    from tests.test_sim_physics_bend_energy import kernel_bend_forces

    quiet_warp()
    out = {}
    h = 0.006
    rng = np.random.default_rng(3)
    pos = be.cylinder_patch(6, h, 0.6 / h, 30.0)[:5] + rng.normal(scale=0.1 * h, size=(5, 6, 3))
    for form in ("chord", "angle"):
        p = ClothParams.from_bending_length(0.012, bend_form=form, bias_factor=1.2, bending_ratio=1.5)
        out[f"force_{form}"] = kernel_bend_forces(pos, p, h)
        for amplitude in (0.05, 0.3, 0.8):
            for seed in range(3):
                out[f"force_random{amplitude:g}_s{seed}_{form}"] = kernel_bend_forces(random_patch(amplitude, seed), p, h)
    chord_drape = None
    for form in ("chord", "angle"):
        for kernel in ("reference", "fast"):
            params = [ClothParams.from_bending_length(0.012, shear_model="cell", bend_form=form) for _ in range(2)]
            model, init = build_drape_model(params, [0, 1], spacing=0.006)
            r = solve(model, init, max_steps=600, check_every=200, kernel=kernel, raise_on_failure=False)
            out[f"drape_{form}_{kernel}"] = r.positions
            if form == "chord" and kernel == "reference":
                chord_drape = r.positions[:1]
    params = [ClothParams.from_bending_length(0.012, shear_model="cell", bend_form="angle")]
    model, _ = build_drape_model(params, [0], spacing=0.006)
    for membrane in (False, True):
        out[f"force_draped_angle_{'all' if membrane else 'bending'}"] = step_forces(model, chord_drape, membrane)
    if drapes:
        rows = []
        for c, seed in DRAPE_CASES:
            p = ClothParams.from_bending_length(c, shear_model="cell", bend_form="angle")
            d = simulate_drapes([p], [seed], spacing=0.006)
            rows.append([c, seed, d.drapes[0].dc_percent, d.drapes[0].nodes, d.drapes[0].steps, d.cpu_seconds])
        out["drapes_c_seed_dc_nodes_steps_cpu"] = np.array(rows, dtype=np.float64)
    return out


def compare(file_a: str, file_b: str) -> dict:
    a, b = np.load(file_a), np.load(file_b)
    summary = {}
    for k in sorted(set(a.files) & set(b.files)):
        if k.startswith("drapes_"):
            continue
        diff = np.abs(a[k] - b[k]).max()
        scale = np.abs(a[k]).max()
        summary[k] = {"max_abs_diff": float(diff), "max_diff_over_max_value": float(diff / scale) if scale else None,
                      "identical": bool(np.array_equal(a[k], b[k]))}
        print(f"{k:34s} max |diff| {diff:.3g}  / max |value| {diff / scale if scale else float('nan'):.2e}  "
              f"identical {np.array_equal(a[k], b[k])}")
    key = "drapes_c_seed_dc_nodes_steps_cpu"
    if key in a.files and key in b.files:
        rows = []
        for ra, rb in zip(a[key], b[key]):
            rows.append({"c_m": ra[0], "seed": int(ra[1]), "dc_a": ra[2], "dc_b": rb[2], "nodes_a": int(ra[3]),
                         "nodes_b": int(rb[3]), "steps_a": int(ra[4]), "steps_b": int(rb[4]), "cpu_s_a": ra[5],
                         "cpu_s_b": rb[5]})
            print(f"drape c = {ra[0] * 100:.1f} cm seed {int(ra[1])}: DC {ra[2]:.3f} / {rb[2]:.3f} % "
                  f"(diff {rb[2] - ra[2]:+.4f}), nodes {int(ra[3])} / {int(rb[3])}, steps {int(ra[4])} / {int(rb[4])}, "
                  f"CPU {ra[5]:.2f} / {rb[5]:.2f} s")
        summary["drapes"] = rows
    return summary


def main() -> None:
    if sys.argv[1] == "--compare":
        summary = compare(sys.argv[2], sys.argv[3])
        if "--json" in sys.argv:
            out = sys.argv[sys.argv.index("--json") + 1]
            with open(out, "w") as fh:
                json.dump({"command": "python benchmarks/bend_angle_identity.py " + " ".join(sys.argv[1:]),
                           "a": sys.argv[2], "b": sys.argv[3], "arrays": summary}, fh, indent=1)
        return
    np.savez(sys.argv[1], **outputs(drapes="--drapes" in sys.argv))


if __name__ == "__main__":
    main()
