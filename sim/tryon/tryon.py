"""One try-on from end to end: body from measurements, garment from its pattern, settle, measure, export.

``run_tryon`` is what the CLI, the benchmark and the GUI call; ``write_scene`` writes the settled garment
and the body as GLB (two named meshes) or PLY (one mesh, vertex colours tell garment from body)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from sim.params import ClothParams
from sim.tryon.body import Body, BodyMeasurements, make_body
from sim.tryon.garment import DEFAULT_LENGTH, DEFAULT_SPACING, Garment, make_garment
from sim.tryon.metrics import tryon_metrics
from sim.tryon.model import DEFAULT_MEMBRANE, TryonModel, build_model
from sim.tryon.settle import DEFAULT_MAX_STEPS, ELEVENTH_ROUND_TWO_STAGE, TENTH_ROUND_SOLVE, SettleResult, settle

# The settle each garment gets unless told otherwise (docs/tryon.md, "A settle per garment"): the A-line and the
# dress take the ninth round's SSOR-Chebyshev solve with its tension gate, which puts both fabrics under 2 % strain
# and keeps their order. The circular skirt falls with settle's own default (4 plain sweeps: falling under the
# better-met bounds, its 2 cm mesh cannot form the soft fabric's folds, flares, and the two fabrics' hems merge)
# and is then polished from that state by the same solve, which keeps its folds (eleventh round).
GARMENT_SETTLE = {"skirt": ELEVENTH_ROUND_TWO_STAGE, "a-line": TENTH_ROUND_SOLVE, "dress": TENTH_ROUND_SOLVE}

GARMENT_COLOUR = (235, 120, 40, 255)
BODY_COLOUR = (200, 190, 180, 255)


@dataclasses.dataclass
class TryonResult:
    body: Body
    garment: Garment
    model: TryonModel
    result: SettleResult
    metrics: dict
    seconds: float
    settle_options: dict = dataclasses.field(default_factory=dict)  # what ``settle`` was given besides its defaults

    @property
    def positions(self) -> np.ndarray:
        return self.result.positions

    def summary(self) -> dict:
        r, p = self.result, self.model.params
        return {
            "garment": self.garment.name, "converged": bool(r.converged), "steps": int(r.steps),
            "sim_time_s": float(r.sim_time), "dt_s": float(r.dt), "final_speed_m_s": float(r.speed),
            "strain_bound_residual_percent": float(r.bound_residual * 100),
            "settle_seconds": float(r.seconds), "settle_cpu_seconds": float(r.cpu_seconds),
            "compile_seconds": float(r.compile_seconds), "seconds": float(self.seconds), "device": r.device,
            "vertices": int(self.garment.n_vertices), "faces": int(len(self.garment.faces)),
            "edges": int(len(self.model.edges)), "seam_vertex_pairs": int(self.garment.seams),
            "body": dataclasses.asdict(self.body.measurements), "waist_height_m": float(self.body.waist_z),
            "bending_length_mm": float(p.bending_length * 1e3), "bending_rigidity_Nm": float(p.bending_rigidity),
            "areal_density_kg_m2": float(p.areal_density),
            "membrane_stiffness_N_m": float(self.model.membrane_stiffness),
            "settle_options": dict(self.settle_options),
            "metrics": self.metrics,
        }


def run_tryon(params: ClothParams, garment: str = "skirt", body: BodyMeasurements | None = None,
              length: float = DEFAULT_LENGTH, spacing: float = DEFAULT_SPACING, seed: int = 0,
              device: str = "cpu", max_steps: int = DEFAULT_MAX_STEPS,
              membrane_stiffness: float = DEFAULT_MEMBRANE, progress: bool = False, grading: dict | None = None,
              garment_settle: bool = True, **settle_options) -> TryonResult:
    """``grading``: the circular skirt's mesh grading (``garment.make_pattern``); the rest go to ``settle``, on top
    of the garment's own settle (``GARMENT_SETTLE``; ``garment_settle=False``: settle's plain defaults)."""
    t0 = time.perf_counter()
    the_body = make_body(body)
    the_garment = make_garment(garment, the_body, length=length, spacing=spacing, seed=seed, grading=grading)
    model = build_model(the_garment, params, membrane_stiffness=membrane_stiffness)
    options = {**(GARMENT_SETTLE.get(garment, {}) if garment_settle else {}), **settle_options}
    result = settle(model, the_garment, the_body, device=device, max_steps=max_steps, progress=progress, **options)
    metrics = tryon_metrics(the_garment, model, the_body, result.positions, device=device)
    return TryonResult(body=the_body, garment=the_garment, model=model, result=result, metrics=metrics,
                       seconds=time.perf_counter() - t0, settle_options=options)


def scene_meshes(result: TryonResult, offset=(0.0, 0.0, 0.0)):
    """(garment, body) as trimesh meshes, shifted by ``offset`` (m)."""
    import trimesh

    shift = np.asarray(offset, dtype=float)
    garment = trimesh.Trimesh(result.positions + shift, result.garment.faces, process=False)
    body = trimesh.Trimesh(result.body.vertices + shift, result.body.faces, process=False)
    garment.visual.vertex_colors = np.tile(GARMENT_COLOUR, (len(garment.vertices), 1))
    body.visual.vertex_colors = np.tile(BODY_COLOUR, (len(body.vertices), 1))
    return garment, body


def write_scene(result: TryonResult, path: str) -> None:
    """GLB: a scene with meshes 'garment' and 'body'; PLY (or OBJ/STL): one mesh of both, the garment's
    vertices first (``summary()["vertices"]`` of them)."""
    import trimesh

    from scanner_io.atomic import atomic_write

    garment, body = scene_meshes(result)
    suffix = path.rsplit(".", 1)[-1].lower()
    if suffix == "glb":
        scene = trimesh.Scene()
        scene.add_geometry(garment, geom_name="garment", node_name="garment")
        scene.add_geometry(body, geom_name="body", node_name="body")
        atomic_write(path, lambda tmp: scene.export(str(tmp), file_type="glb"))
    else:
        both = trimesh.util.concatenate([garment, body])
        atomic_write(path, lambda tmp: both.export(str(tmp), file_type=suffix))
