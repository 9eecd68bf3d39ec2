"""The 3D scene: measured drape (mesh, Bezier surface, section point clouds, Fourier curves) on the left,
simulated cloth on the right, each on its own pedestal, so that measured and simulated stand side by side.

Scene nodes live on the server's shared scene, so every connected browser shows the same thing.
"""

from __future__ import annotations

import threading

import numpy as np

from workbench.app.adapters import CAMERA_COLOURS, fourier_curve

MEASURED_X = -0.2  # m: the two drapes stand 0.4 m apart (sample radius 0.15 m)
SIMULATED_X = 0.2
PEDESTAL_RADIUS = 0.09
MESH_COLOUR = (150, 150, 160)
SURFACE_COLOUR = (90, 170, 255)
CLOTH_COLOUR = (255, 140, 0)  # the browser test looks for this colour in the screenshot
SUN_POSITION = (0.4, -0.8, 1.2)  # the directional light shines from here towards the origin (three.js):
# from above, in front (the camera's side) and a little to the right, so that folds are shaded


def grid_segments(width: float, height: float, cell: float, z: float) -> np.ndarray:
    """(N, 2, 3) line segments of a ``width`` x ``height`` grid of ``cell`` squares at height ``z``."""
    xs = np.arange(-width / 2, width / 2 + 1e-9, cell)
    ys = np.arange(-height / 2, height / 2 + 1e-9, cell)
    seg = [[(x, -height / 2, z), (x, height / 2, z)] for x in xs] + \
          [[(-width / 2, y, z), (width / 2, y, z)] for y in ys]
    return np.asarray(seg, np.float32)


def level_colour(k: int, n: int) -> tuple[int, int, int]:
    """Colour of level k of n (top = yellow, bottom = purple): used when points have no camera."""
    t = k / max(n - 1, 1)
    return (int(250 - 130 * t), int(220 - 180 * t), int(40 + 160 * t))


def residual_colours(values_mm: np.ndarray, limit_mm: float = 10.0) -> np.ndarray:
    """Diverging colour map: blue = simulated inside the measured curve, red = outside, white = match."""
    t = np.clip(np.asarray(values_mm, float) / limit_mm, -1.0, 1.0)[:, None]
    white, red, blue = np.array([245, 245, 245]), np.array([220, 30, 30]), np.array([30, 80, 230])
    return np.where(t >= 0, white + t * (red - white), white - t * (blue - white)).astype(np.uint8)


class SceneView:
    """Owns the scene nodes and updates them from controller events (any thread)."""

    def __init__(self, server):
        self.server = server
        self.scene = server.scene
        self._lock = threading.Lock()
        self.nodes: dict[str, object] = {}
        self._cloth_faces_n = -1
        self.scene.set_up_direction("+z")
        # A browser without a GPU (Chromium's software WebGL, 4x multisampled) pays per pixel, per sample
        # and per light for every frame, and it redraws the whole scene for each cloth update; so the
        # scene is lit and drawn cheaply (measured per frame in docs/gui.md, benchmark): no image-based
        # lighting and no shadow maps (~3x per frame), one directional light plus a hemisphere light
        # instead of viser's two default directional lights, toon-shaded pedestals and a grid of thin
        # screen-space lines instead of the shaded grid plane.
        self.scene.configure_environment_map(None)
        self.scene.configure_default_lights(False, cast_shadow=False)
        self.scene.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255), ground_color=(90, 90, 100),
                                        intensity=1.2)
        self.scene.add_light_directional("/light/sun", intensity=2.2, position=SUN_POSITION)
        camera = server.initial_camera
        camera.position, camera.look_at = (0.0, -0.62, 0.32), (0.0, 0.0, -0.07)
        for name, x in (("measured", MEASURED_X), ("simulated", SIMULATED_X)):
            self.scene.add_frame(f"/{name}", position=(x, 0.0, 0.0), show_axes=False)
            self.scene.add_cylinder(f"/{name}/pedestal", radius=PEDESTAL_RADIUS, height=0.15,
                                    color=(125, 125, 135), position=(0.0, 0.0, -0.0755), material="toon3",
                                    cast_shadow=False, receive_shadow=False)
            self.scene.add_label(f"/{name}/label", name, position=(0.0, 0.0, 0.04), anchor="bottom-center")
        self.scene.add_line_segments("/grid", grid_segments(0.9, 0.5, 0.05, z=-0.151), colors=(190, 190, 195),
                                     thickness=1.0, thickness_units="screen")

    def _put(self, key: str, handle) -> None:
        with self._lock:
            old = self.nodes.pop(key, None)
            self.nodes[key] = handle
        if old is not None and old is not handle:
            try:
                old.remove()
            except Exception:  # noqa: BLE001 - already gone (e.g. replaced by name)
                pass

    def _drop(self, prefix: str) -> None:
        with self._lock:
            keys = [k for k in self.nodes if k.startswith(prefix)]
            handles = [self.nodes.pop(k) for k in keys]
        for handle in handles:
            handle.remove()

    def contents(self) -> list[str]:
        """Names of what the scene shows (for the status text and the tests)."""
        with self._lock:
            return sorted(self.nodes)

    # ------------------------------------------------------------------ measured side
    def show_measured(self, mesh, levels: list[dict]) -> None:
        self._drop("measured/")
        if mesh is not None:
            self._put("measured/mesh", self.scene.add_mesh_simple(
                "/measured/mesh", np.asarray(mesh.vertices), np.asarray(mesh.faces), color=MESH_COLOUR,
                opacity=0.35, side="double"))
        for k, level in enumerate(levels):
            pts = np.asarray(level["points"], float)
            if len(pts):
                camera = level.get("camera")
                if camera is not None:
                    colours = np.asarray(CAMERA_COLOURS, np.uint8)[np.asarray(camera) % len(CAMERA_COLOURS)]
                else:
                    colours = np.asarray(level_colour(k, len(levels)), np.uint8)
                self._put(f"measured/section{k}", self.scene.add_point_cloud(
                    f"/measured/section{k}", pts.astype(np.float32), colours, point_size=0.003,
                    point_shape="circle"))
            curve = fourier_curve(level["a"], level["b"], level["z_m"])
            segments = np.stack([curve, np.roll(curve, -1, axis=0)], axis=1)
            self._put(f"measured/fourier{k}", self.scene.add_line_segments(
                f"/measured/fourier{k}", segments.astype(np.float32), colors=(255, 255, 255), thickness=0.0015))

    def show_surface(self, mesh) -> None:
        self._put("measured/surface", self.scene.add_mesh_simple(
            "/measured/surface", np.asarray(mesh.vertices), np.asarray(mesh.faces), color=SURFACE_COLOUR,
            side="double", opacity=0.8))

    # ------------------------------------------------------------------ simulated side
    def show_cloth(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        """Update the simulated cloth; a same-topology update only resends the vertices (fast path)."""
        vertices = np.asarray(vertices, np.float32)
        with self._lock:
            handle = self.nodes.get("simulated/cloth")
            same = handle is not None and self._cloth_faces_n == len(faces) and len(handle.vertices) == len(vertices)
        if same:
            handle.vertices = vertices
            return
        self._cloth_faces_n = len(faces)
        self._put("simulated/cloth", self.scene.add_mesh_simple(
            "/simulated/cloth", vertices, np.asarray(faces, np.uint32), color=CLOTH_COLOUR, side="double",
            cast_shadow=False, receive_shadow=False))  # shadow passes triple the cost of a live update

    def show_residuals(self, residuals: dict) -> None:
        """Simulated section points coloured by their radial residual against the measured Fourier curve."""
        self._drop("simulated/residual")
        for k, level in enumerate(residuals["levels"]):
            pts = np.asarray(level.get("points", ()), float)
            if len(pts):
                self._put(f"simulated/residual{k}", self.scene.add_point_cloud(
                    f"/simulated/residual{k}", pts.astype(np.float32), residual_colours(level["residual_mm"]),
                    point_size=0.004, point_shape="circle"))
