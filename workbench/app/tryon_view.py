"""Virtual fitting in the GUI: two fabrics' settled garments side by side on the same body (issue #9).

``show_tryon_side_by_side(server, results)`` adds, under ``/tryon``, one mannequin per result, spaced
along x, each wearing its settled garment, with a label giving the fabric's bending length and the
measured hem circumference and node count. It holds no numerics: the results come from
``sim.tryon.tryon.run_tryon`` (which the caller runs in a worker, as the app does for simulations).
"""

from __future__ import annotations

import numpy as np

BODY_COLOUR = (205, 195, 185)
GARMENT_COLOURS = ((235, 120, 40), (60, 120, 220), (90, 170, 90))
SEPARATION = 0.8  # m between the mannequins


def tryon_label(result) -> str:
    m = result.metrics
    nodes = m["hem_nodes"] if m["hem_nodes"] is not None else "?"
    return (f"c = {result.model.params.bending_length * 1e3:.0f} mm: hem {m['hem_circumference_mm']:.0f} mm, "
            f"{nodes} nodes")


def show_tryon_side_by_side(server, results, labels=None, root: str = "/tryon") -> dict:
    """Add the mannequins and garments of ``results`` (TryonResult, typically two fabrics on the same body)
    to ``server.scene``; returns the scene handles by name so the caller can remove or update them."""
    scene = server.scene
    handles = {}
    n = len(results)
    for k, result in enumerate(results):
        x = (k - 0.5 * (n - 1)) * SEPARATION
        name = f"{root}/fabric{k}"
        handles[name] = scene.add_frame(name, position=(x, 0.0, 0.0), show_axes=False)
        handles[f"{name}/body"] = scene.add_mesh_simple(
            f"{name}/body", vertices=result.body.vertices.astype(np.float32),
            faces=result.body.faces.astype(np.uint32), color=BODY_COLOUR, flat_shading=False)
        handles[f"{name}/garment"] = scene.add_mesh_simple(
            f"{name}/garment", vertices=result.positions.astype(np.float32),
            faces=result.garment.faces.astype(np.uint32), color=GARMENT_COLOURS[k % len(GARMENT_COLOURS)],
            side="double", flat_shading=False)
        text = labels[k] if labels is not None else tryon_label(result)
        top = float(result.body.vertices[:, 2].max())
        handles[f"{name}/label"] = scene.add_label(f"{name}/label", text, position=(0.0, 0.0, top + 0.08),
                                                   anchor="bottom-center")
    return handles
