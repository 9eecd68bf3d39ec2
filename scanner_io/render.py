"""The virtual rig renderer: what each camera photographs, for a drape mesh whose truth is known.

A laser-on frame shows the laser curve (the mesh cut by the laser plane at the frame height) as each camera
sees it: parts hidden by the fabric itself are removed by a visibility test against the mesh, the visible
part is drawn as a Gaussian stripe whose width comes from the laser sheet's thickness and the lens blur,
modulated by laser speckle, on top of the ambient scene, with shot and read noise, and quantised (so a
bright stripe saturates). The laser-off frame is the same ambient scene with fresh noise.

Assumptions (stated, not hidden): the laser sheets light the whole curve (the rig's mirrors bring the
sheet in from all sides, paper §2), the pedestal post is matte black, and the calibration element and
checkerboards are rendered without the drape.
"""

from __future__ import annotations

import zlib

import cv2
import numpy as np
import trimesh
from scipy.special import ndtr

from scanner_io.errors import InputError
from scanner_io.rig import Camera, RigDescription, corners_of_element, distort_normalized, undistort_pixels

# --------------------------------------------------------------------------------------------------
# geometry helpers


def laser_curve(mesh: trimesh.Trimesh, z: float) -> np.ndarray:
    """Segments (n, 2, 3) of the mesh cut by the horizontal plane at height ``z`` (the lit curve)."""
    segs = trimesh.intersections.mesh_plane(mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, z])
    return np.asarray(segs, float).reshape(-1, 2, 3)


def sample_segments(segs: np.ndarray, cam: Camera, frame_z: float, spacing_px: float = 0.35):
    """Points along the segments, spaced at most ``spacing_px`` in the image; returns (points, ds_px)."""
    if len(segs) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    a, b = segs[:, 0], segs[:, 1]
    la = cam.project(a, frame_z)
    lb = cam.project(b, frame_z)
    length = np.linalg.norm(lb - la, axis=1)
    length = np.where(np.isfinite(length), length, 0.0)
    n = np.maximum(1, np.ceil(length / spacing_px).astype(int))
    seg_id = np.repeat(np.arange(len(segs)), n)
    # midpoints of n equal sub-intervals: each sample stands for ds = length / n pixels of curve
    start = np.cumsum(n) - n
    t = (np.arange(n.sum()) - np.repeat(start, n) + 0.5) / np.repeat(n, n)
    pts = a[seg_id] + (b - a)[seg_id] * t[:, None]
    ds = (length / n)[seg_id]
    return pts, ds


def visible(mesh: trimesh.Trimesh, cam: Camera, frame_z: float, points: np.ndarray,
            tol_m: float = 3e-4) -> np.ndarray:
    """True where a point (on the mesh) is not hidden from the camera by another part of the mesh.

    A z-buffer in the camera's undistorted normalised image plane: triangles are binned on a grid, each
    point is tested against the triangles of its cell, and it is hidden if one of them crosses its line of
    sight more than ``tol_m`` in front of it. Exact ray-triangle tests, but vectorised (trimesh's
    pure-Python ray caster takes ~1 ms a ray here).
    """
    if len(points) == 0:
        return np.zeros(0, bool)
    V = cam.world_to_camera(mesh.vertices, frame_z)
    F = np.asarray(mesh.faces)
    front = (V[F, 2] > 1e-6).all(axis=1)
    F = F[front]
    q = V[:, :2] / np.maximum(V[:, 2:3], 1e-9)
    P = cam.world_to_camera(points, frame_z)
    p = P[:, :2] / P[:, 2:3]
    T = q[F]  # (F, 3, 2)
    lo, hi = T.min(axis=1), T.max(axis=1)
    cell = max(float(np.median((hi - lo).max(axis=1))), 1e-6)
    origin = np.minimum(lo.min(axis=0), p.min(axis=0)) - cell
    i0 = np.floor((lo - origin) / cell).astype(np.int64)
    i1 = np.floor((hi - origin) / cell).astype(np.int64)
    ny = int(max(i1[:, 1].max(), np.floor((p[:, 1] - origin[1]) / cell).max())) + 2
    # enumerate (cell, triangle) pairs; triangles span only a few cells because the cell is their size
    spans = (i1 - i0 + 1)
    counts = spans[:, 0] * spans[:, 1]
    tri = np.repeat(np.arange(len(F)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cx = i0[tri, 0] + local // spans[tri, 1]
    cy = i0[tri, 1] + local % spans[tri, 1]
    key = cx * ny + cy
    order = np.argsort(key, kind="stable")
    key, tri = key[order], tri[order]
    pc = np.floor((p - origin) / cell).astype(np.int64)
    pkey = pc[:, 0] * ny + pc[:, 1]
    s = np.searchsorted(key, pkey, "left")
    e = np.searchsorted(key, pkey, "right")
    m = e - s
    pt = np.repeat(np.arange(len(p)), m)
    cand = tri[np.repeat(s, m) + (np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m))]
    # 2-D point-in-triangle (barycentric), then the depth where the line of sight crosses the triangle
    t0, t1, t2 = T[cand, 0], T[cand, 1], T[cand, 2]
    pp = p[pt]
    v0, v1, v2 = t1 - t0, t2 - t0, pp - t0
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
        w = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    inside = (u >= 0) & (w >= 0) & (u + w <= 1) & np.isfinite(u) & np.isfinite(w)
    A = V[F[cand[inside], 0]]
    B = V[F[cand[inside], 1]]
    C = V[F[cand[inside], 2]]
    n = np.cross(B - A, C - A)
    d = np.c_[pp[inside], np.ones(inside.sum())]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (n * A).sum(1) / (n * d).sum(1)  # z of the crossing (d has z = 1)
    hides = np.isfinite(depth) & (depth > 0) & (depth < P[pt[inside], 2] - tol_m)
    hidden = np.zeros(len(p), bool)
    hidden[pt[inside][hides]] = True
    return ~hidden


# --------------------------------------------------------------------------------------------------
# image formation


def _seed(*parts) -> int:
    return zlib.crc32(repr(parts).encode())


def splat_line(shape: tuple[int, int], uv: np.ndarray, weight: np.ndarray, sigma: np.ndarray,
               box: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """Sum of 2-D Gaussians (unit integral x weight) at sub-pixel positions ``uv`` (N, 2): a drawn stripe.

    Each point is spread bilinearly onto its four pixels (which keeps its centroid exactly) and the
    result is blurred with a Gaussian; points are grouped by sigma (to 5 %) so that the stripe's width
    can vary along it. Only the bounding box of the points (plus the kernel) is computed: returns the
    patch and its box (y0, y1, x0, x1) in the image.
    """
    h, w = shape
    ok = np.isfinite(uv).all(axis=1)
    uv, weight, sigma = uv[ok], weight[ok], sigma[ok]
    if len(uv) == 0:
        return np.zeros((0, 0)), (0, 0, 0, 0)
    r = int(np.ceil(4 * sigma.max())) + 2
    # points just outside the frame still light its border pixels: work on the frame grown by r
    x0, y0 = max(int(np.floor(uv[:, 0].min())) - r, -r), max(int(np.floor(uv[:, 1].min())) - r, -r)
    x1, y1 = min(int(np.ceil(uv[:, 0].max())) + r + 1, w + r), min(int(np.ceil(uv[:, 1].max())) + r + 1, h + r)
    ph, pw = y1 - y0, x1 - x0
    out = np.zeros((ph, pw), np.float32)
    groups = np.round(np.log(np.maximum(sigma, 0.3)) / np.log(1.05)).astype(int)
    for gval in np.unique(groups):
        sel = groups == gval
        u = uv[sel, 0] - x0
        v = uv[sel, 1] - y0
        iu, iv = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fu, fv = u - iu, v - iv
        acc = np.zeros(ph * pw + 1)
        for du, dv, wt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
            x, y = iu + du, iv + dv
            inb = (x >= 0) & (x < pw) & (y >= 0) & (y < ph)
            acc += np.bincount(np.where(inb, y * pw + x, ph * pw), weights=weight[sel] * wt, minlength=ph * pw + 1)
        sg = float(np.exp(gval * np.log(1.05)))
        # the bilinear spread is itself a blur of variance 1/6 px^2 per axis on average; take it out
        sg_eff = float(np.sqrt(max(sg ** 2 - 1.0 / 6.0, 0.09)))
        out += cv2.GaussianBlur(acc[:-1].reshape(ph, pw).astype(np.float32), (0, 0), sg_eff)
    cy0, cx0 = max(-y0, 0), max(-x0, 0)
    cy1, cx1 = ph - max(y1 - h, 0), pw - max(x1 - w, 0)
    return out[cy0:cy1, cx0:cx1], (y0 + cy0, y0 + cy1, x0 + cx0, x0 + cx1)


def ambient_scene(cam: Camera, imaging: dict, seed: int) -> np.ndarray:
    """Room light on the fabric and housing: a smooth, camera-specific field (DN)."""
    w, h = cam.resolution
    rng = np.random.default_rng(_seed("ambient", seed, cam.index))
    coarse = rng.random((6, 9)).astype(np.float32)
    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return float(imaging.get("ambient_dn", 18)) + float(imaging.get("ambient_variation_dn", 10)) * (field - 0.5)


def expose(scene: np.ndarray, imaging: dict, bit_depth: int, rng: np.random.Generator) -> np.ndarray:
    """Sensor: shot noise (variance = gain x signal), read noise, quantisation with saturation."""
    gain = float(imaging.get("shot_noise_gain", 0.08))
    read = float(imaging.get("read_noise_dn", 1.5))
    scene = np.maximum(scene, 0).astype(np.float32)
    noise = rng.standard_normal(scene.shape, dtype=np.float32)
    img = scene + noise * np.sqrt(gain * scene + read * read)
    top = 255 if bit_depth <= 8 else 65535
    scale = 1.0 if bit_depth <= 8 else 257.0  # DN in the rig file are 8-bit; 16-bit frames are rescaled
    img = np.clip(np.rint(img * scale), 0, top)
    return img.astype(np.uint8 if bit_depth <= 8 else np.uint16)


def pixel_plane_coords(cam: Camera, plane_point: np.ndarray, plane_u: np.ndarray, plane_v: np.ndarray,
                       step: int = 8):
    """For every pixel, where its line of sight meets a plane: the plane's (u, v) coordinates (m), how
    far u and v move per pixel there (m/px, for antialiasing), and whether the ray hits the plane.

    Everything is in camera coordinates. Computed on a grid every ``step`` px and interpolated (the map
    is smooth: the interpolation error is far below 0.01 px). Returns float32 images (u, v, gu, gv, hit).
    """
    w, h = cam.resolution
    gx = np.arange(0, w + 2 * step, step, dtype=np.float64)
    gy = np.arange(0, h + 2 * step, step, dtype=np.float64)
    X, Y = np.meshgrid(gx, gy)
    xn = undistort_pixels(np.stack([X.ravel(), Y.ravel()], axis=1), cam.K, cam.dist)
    d = np.c_[xn, np.ones(len(xn))]
    n = np.cross(plane_u, plane_v)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_point @ n) / (d @ n)
    hit = (np.isfinite(t) & (t > 0)).reshape(X.shape)
    X3 = d * np.where(hit.ravel(), t, 0)[:, None] - plane_point
    u = (X3 @ plane_u).reshape(X.shape)
    v = (X3 @ plane_v).reshape(X.shape)
    gu = np.hypot(*np.gradient(u, step))  # |grad u| in m per px
    gv = np.hypot(*np.gradient(v, step))
    # grid node (i, j) sits at pixel (i step, j step): an affine warp with that inverse map, no map arrays
    M = np.array([[1.0 / step, 0, 0], [0, 1.0 / step, 0]])

    def up(a):
        return cv2.warpAffine(a.astype(np.float32), M, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)

    # u and v relative to the grid's mean keep float32's precision (~1e-9 m here)
    u0, v0 = float(u[hit].mean()) if hit.any() else 0.0, float(v[hit].mean()) if hit.any() else 0.0
    return up(u - u0) + np.float32(u0), up(v - v0) + np.float32(v0), up(gu), up(gv), up(hit.astype(np.float32)) > 0.999


def _edge_blend(signed_px: np.ndarray, blur_px: float) -> np.ndarray:
    """Antialiased coverage of the region signed_px > 0 (signed distance in pixels): a pixel box filter
    plus lens blur. The error function is evaluated only near edges; elsewhere coverage is 0 or 1."""
    sigma = np.sqrt(1.0 / 12.0 + blur_px ** 2)
    out = (signed_px > 0).astype(np.float32)
    near = np.abs(signed_px) < 5 * sigma
    out[near] = ndtr(signed_px[near] / sigma)
    return out


# --------------------------------------------------------------------------------------------------


class VirtualRig:
    """Renders every frame the real rig would take, for one drape mesh (pedestal frame, metres).

    ``seed`` fixes all noise; the same call always gives the same image.
    """

    def __init__(self, rig: RigDescription, drape_mesh: trimesh.Trimesh | None, seed: int = 0):
        self.rig = rig
        self.mesh = drape_mesh
        self.seed = int(seed)
        self.imaging = dict(rig.imaging)
        self._curves: dict[float, np.ndarray] = {}

    def _camera(self, camera: int) -> Camera:
        if not 0 <= int(camera) < len(self.rig.cameras):
            raise InputError(f"camera {camera} does not exist (rig has {len(self.rig.cameras)})")
        return self.rig.cameras[int(camera)]

    def _curve(self, z: float) -> np.ndarray:
        key = round(float(z), 9)
        if key not in self._curves:
            self._curves[key] = laser_curve(self.mesh, z) if self.mesh is not None else np.zeros((0, 2, 3))
        return self._curves[key]

    def stripe_truth(self, camera: int, frame_z: float):
        """The visible laser-curve samples: (points (N, 3) m, pixels (N, 2) distorted, ds_px (N,))."""
        cam = self._camera(camera)
        pts, ds = sample_segments(self._curve(frame_z), cam, frame_z)
        vis = visible(self.mesh, cam, frame_z, pts) if len(pts) else np.zeros(0, bool)
        uv = cam.project(pts[vis], frame_z)
        w, h = cam.resolution
        inside = np.isfinite(uv).all(1) & (uv[:, 0] > -5) & (uv[:, 0] < w + 5) & (uv[:, 1] > -5) & (uv[:, 1] < h + 5)
        return pts[vis][inside], uv[inside], ds[vis][inside]

    def render_level(self, camera: int, frame_z: float, laser_on: bool = True) -> np.ndarray:
        """The camera's frame with the frame at height ``frame_z`` (m), laser on or off."""
        cam = self._camera(camera)
        w, h = cam.resolution
        im = self.imaging
        scene = ambient_scene(cam, im, self.seed).astype(np.float32)
        if laser_on and self.mesh is not None:
            pts, uv, ds = self.stripe_truth(camera, frame_z)
            if len(pts):
                # the sheet's thickness, seen by this camera: displacement of a point moved by sigma in z
                sheet = float(self.rig.laser.get("sheet_sigma_m", 3.5e-4))
                up = cam.project(pts + [0, 0, sheet], frame_z)
                sig_sheet = np.linalg.norm(up - uv, axis=1)
                blur = float(im.get("blur_sigma_px", 0.6))
                sigma = np.sqrt(sig_sheet ** 2 + blur ** 2 + 0.25 ** 2)
                peak = float(self.rig.laser.get("peak_dn", 150))
                if im.get("saturate", False):
                    peak *= float(im.get("saturation_factor", 2.5))
                # line density 1/px of Gaussians with this sigma has a cross-profile peak of 1/(sqrt(2 pi) sigma)
                weight = ds * peak * np.sqrt(2 * np.pi) * sigma
                stripe, (y0, y1, x0, x1) = splat_line((h, w), uv, weight, sigma)
                rng_s = np.random.default_rng(_seed("speckle", self.seed, camera, round(frame_z, 7)))
                grain = float(im.get("speckle_grain_px", 1.5))
                contrast = float(im.get("speckle_contrast", 0.25))
                sp = rng_s.standard_normal(stripe.shape, dtype=np.float32)
                sp = cv2.GaussianBlur(sp, (0, 0), grain)
                sp *= contrast / max(float(sp.std()), 1e-9)
                scene[y0:y1, x0:x1] += stripe * np.maximum(1.0 + sp, 0.0)
        rng = np.random.default_rng(_seed("noise", self.seed, camera, round(frame_z, 7), bool(laser_on)))
        return expose(scene, im, cam.bit_depth, rng)

    def render_calibration(self, camera: int, frame_z: float | None = None) -> np.ndarray:
        """The calibration element (a bright square plate in the laser plane), without the drape.

        The cameras ride with the laser plane, so the picture is the same at every frame height.
        """
        cam = self._camera(camera)
        el = self.rig.calibration_element
        R = cam.R
        origin = -cam.position @ R.T  # laser-plane origin in camera coordinates
        u, v, gu, gv, hit = pixel_plane_coords(cam, origin, R @ np.array([1.0, 0, 0]), R @ np.array([0, 1.0, 0]))
        rot = np.deg2rad(float(el.get("rotation_deg", 0.0))) + np.pi / 4  # corners on the axes
        c = np.asarray(el.get("centre_m", [0.0, 0.0]), float)
        ca, sa = np.float32(np.cos(rot)), np.float32(np.sin(rot))
        a = (u - np.float32(c[0])) * ca + (v - np.float32(c[1])) * sa
        b = -(u - np.float32(c[0])) * sa + (v - np.float32(c[1])) * ca
        # pixels per metre along a and b: the edges are lines a = const and b = const
        ga = np.sqrt((gu * ca) ** 2 + (gv * sa) ** 2)
        gb = np.sqrt((gu * sa) ** 2 + (gv * ca) ** 2)
        half = np.float32(float(el["side_m"]) / 2)
        signed = np.minimum((half - np.abs(a)) / ga, (half - np.abs(b)) / gb)  # px, > 0 inside
        cover = _edge_blend(signed, float(self.imaging.get("blur_sigma_px", 0.6))) * hit
        bg, fg = float(el.get("background_dn", 12)), float(el.get("albedo_dn", 200))
        scene = bg + (fg - bg) * cover
        rng = np.random.default_rng(_seed("calib", self.seed, camera))
        return expose(scene, self.imaging, cam.bit_depth, rng)

    def element_corners_px(self, camera: int, distort: bool = True) -> np.ndarray:
        """Ground truth: the element's corners (4, 2) in the image, in corners_of_element order."""
        cam = self._camera(camera)
        xy = corners_of_element(self.rig.calibration_element)
        return cam.project(np.c_[xy, np.zeros(4)], 0.0, distort=distort)

    def checkerboard_pose(self, camera: int, view: int) -> tuple[np.ndarray, np.ndarray]:
        """Board pose in camera coordinates (R (3, 3) board -> camera, origin (3,)) for a view, seeded."""
        cb = self.rig.checkerboard
        nx, ny = cb.get("inner_corners", [9, 6])
        s = float(cb.get("square_m", 0.02))
        dist = float(cb.get("distance_m", 0.42))
        cam = self._camera(camera)
        w, h = cam.resolution
        rng = np.random.default_rng(_seed("board", self.seed, camera, view))
        # the whole board (with its margin) must be in the frame; corners near the image edges are what
        # constrain the distortion, so aim anywhere and retry until it fits
        outline = np.array([[-2, -2], [nx + 1, -2], [nx + 1, ny + 1], [-2, ny + 1]], float) * s
        for _ in range(200):
            ax, ay, az = np.deg2rad(rng.uniform([-35, -35, -20], [35, 35, 20]))
            Rb = cv2.Rodrigues(np.array([0.0, 0.0, az]))[0] @ cv2.Rodrigues(np.array([0.0, ay, 0.0]))[0] \
                @ cv2.Rodrigues(np.array([ax, 0.0, 0.0]))[0]
            px = rng.uniform([0.15 * w, 0.15 * h], [0.85 * w, 0.85 * h])
            ray = np.array([(px[0] - cam.K[0, 2]) / cam.K[0, 0], (px[1] - cam.K[1, 2]) / cam.K[1, 1], 1.0])
            centre = ray * dist * rng.uniform(0.9, 1.15)
            origin = centre - Rb @ np.array([(nx - 1) * s / 2, (ny - 1) * s / 2, 0.0])
            P = origin + np.c_[outline, np.zeros(4)] @ Rb.T
            uv = distort_normalized(P[:, :2] / P[:, 2:3], cam.dist) @ cam.K[:2, :2].T + cam.K[:2, 2]
            if (P[:, 2] > 0).all() and (uv > 2).all() and (uv[:, 0] < w - 3).all() and (uv[:, 1] < h - 3).all():
                break
        return Rb, origin

    def checkerboard_corners_px(self, camera: int, view: int) -> np.ndarray:
        """Ground truth inner corners (nx*ny, 2), row by row, distorted pixels."""
        cam = self._camera(camera)
        nx, ny = self.rig.checkerboard.get("inner_corners", [9, 6])
        s = float(self.rig.checkerboard.get("square_m", 0.02))
        Rb, o = self.checkerboard_pose(camera, view)
        gx, gy = np.meshgrid(np.arange(nx) * s, np.arange(ny) * s)
        P = o + np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1) @ Rb.T
        xn = P[:, :2] / P[:, 2:3]
        return distort_normalized(xn, cam.dist) @ cam.K[:2, :2].T + cam.K[:2, 2]

    def render_checkerboard(self, camera: int, view: int) -> np.ndarray:
        """A printed checkerboard held in front of the camera in a seeded random pose."""
        cam = self._camera(camera)
        cb = self.rig.checkerboard
        nx, ny = cb.get("inner_corners", [9, 6])
        s = float(cb.get("square_m", 0.02))
        Rb, o = self.checkerboard_pose(camera, view)
        u, v, gu, gv, hit = pixel_plane_coords(cam, o, Rb[:, 0], Rb[:, 1])
        s = np.float32(s)

        def wave(t):  # signed distance to the nearest grid line, sign alternating per square
            m = np.mod(t, 2 * s)
            return np.where(m < s, np.minimum(m, s - m), -np.minimum(m - s, 2 * s - m))

        blur = float(self.imaging.get("blur_sigma_px", 0.6))
        wu, wv = wave(u) / gu, wave(v) / gv  # px
        # the printed squares span one square beyond the inner corners; a white margin surrounds them
        inner = np.minimum(np.minimum((u + s) / gu, (nx * s - u) / gu), np.minimum((v + s) / gv, (ny * s - v) / gv))
        board = np.minimum(np.minimum((u + 2 * s) / gu, ((nx + 1) * s - u) / gu),
                           np.minimum((v + 2 * s) / gv, ((ny + 1) * s - v) / gv))
        dark = _edge_blend(np.minimum(np.sign(wu * wv) * np.minimum(np.abs(wu), np.abs(wv)), inner), blur)
        on_board = _edge_blend(board, blur) * hit
        white, black, bg = 210.0, 25.0, 8.0
        paper = white - (white - black) * dark
        scene = bg + (paper - bg) * on_board
        rng = np.random.default_rng(_seed("checker", self.seed, camera, view))
        return expose(scene, self.imaging, cam.bit_depth, rng)
