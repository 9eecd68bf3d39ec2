"""Virtual fitting in the GUI: two fabrics' settled garments side by side on the same body (issue #9).

``show_tryon_side_by_side(server, results)`` adds, under ``/tryon``, one mannequin per result, spaced
along x, each wearing its settled garment, with a label giving the fabric's bending length and the
measured hem circumference and node count. It holds no numerics: the results come from
``sim.tryon.tryon.run_tryon`` (which the app runs in a worker process, :mod:`workbench.app.tryon`), either
as ``TryonResult`` objects or as the plain-array dicts of :func:`tryon_payload` that a worker sends back.
"""

from __future__ import annotations

import numpy as np

BODY_COLOUR = (205, 195, 185)
GARMENT_COLOURS = ((235, 120, 40), (60, 120, 220), (90, 170, 90))
SEPARATION = 0.8  # m between the mannequins


def tryon_payload(result, source: str = "") -> dict:
    """The plain arrays and numbers of a ``TryonResult`` that the view and the panel need (picklable, so a
    worker process can send it back; the result itself holds Warp-side state)."""
    m = result.metrics
    return {"source": source, "garment": result.garment.name,
            "garment_vertices": np.asarray(result.positions, np.float32),
            "garment_faces": np.asarray(result.garment.faces, np.uint32),
            "body_vertices": np.asarray(result.body.vertices, np.float32),
            "body_faces": np.asarray(result.body.faces, np.uint32),
            "bending_length_mm": float(result.model.params.bending_length * 1e3),
            "hem_circumference_mm": float(m["hem_circumference_mm"]), "hem_nodes": m["hem_nodes"],
            "vertices": int(result.garment.n_vertices), "steps": int(result.result.steps),
            "converged": bool(result.result.converged), "metrics": dict(m)}


def _as_payload(result) -> dict:
    return result if isinstance(result, dict) else tryon_payload(result)


def tryon_label(result) -> str:
    p = _as_payload(result)
    nodes = p["hem_nodes"] if p["hem_nodes"] is not None else "?"
    return f"c = {p['bending_length_mm']:.0f} mm: hem {p['hem_circumference_mm']:.0f} mm, {nodes} nodes"


def show_tryon_side_by_side(server, results, labels=None, root: str = "/tryon",
                            origin=(0.0, 0.0, 0.0)) -> dict:
    """Add the mannequins and garments of ``results`` (TryonResult or :func:`tryon_payload` dicts, typically
    two fabrics on the same body) to ``server.scene``, centred on ``origin``; returns the scene handles by
    name so the caller can remove or update them."""
    scene = server.scene
    handles = {}
    n = len(results)
    for k, result in enumerate(results):
        p = _as_payload(result)
        x = (k - 0.5 * (n - 1)) * SEPARATION
        name = f"{root}/fabric{k}"
        handles[name] = scene.add_frame(name, position=(origin[0] + x, origin[1], origin[2]), show_axes=False)
        handles[f"{name}/body"] = scene.add_mesh_simple(
            f"{name}/body", vertices=p["body_vertices"], faces=p["body_faces"], color=BODY_COLOUR,
            flat_shading=False, cast_shadow=False, receive_shadow=False)
        handles[f"{name}/garment"] = scene.add_mesh_simple(
            f"{name}/garment", vertices=p["garment_vertices"], faces=p["garment_faces"],
            color=GARMENT_COLOURS[k % len(GARMENT_COLOURS)], side="double", flat_shading=False,
            cast_shadow=False, receive_shadow=False)
        text = labels[k] if labels is not None else tryon_label(p)
        top = float(p["body_vertices"][:, 2].max())
        handles[f"{name}/label"] = scene.add_label(f"{name}/label", text, position=(0.0, 0.0, top + 0.08),
                                                   anchor="bottom-center")
    return handles
