"""The sixth round's strain-limiter variants (docs/tryon.md, "Strain, sixth round"): the Jacobi limiter
(``kernels.limit_triangles_jacobi`` + ``apply_average``, ``settle(strain_limiting="jacobi")``) and the
contact-aware one (``kernels.limit_triangles_contact``), on small sheets against what they claim."""

from __future__ import annotations

import numpy as np
import pytest

from sim.tryon.model import colour_edges, principal_stretches, rest_frames
from sim.tryon.patterns import polar_piece

LIMIT, COMPRESSION = 0.01, 0.019


def _sheet(spacing=0.03):
    """A 20 cm annular sector (the pattern code's own meshing) with its triangles sorted by colour."""
    piece = polar_piece("sector", 0.3, 0.5, 0.0, 1.0, spacing)
    faces = piece.faces
    colour = colour_edges(faces, len(piece.uv))
    order = np.argsort(colour, kind="stable")
    start = np.searchsorted(colour[order], np.arange(colour.max() + 2))
    return piece.uv, faces[order], start


def _arrays(uv, faces, inv_mass):
    import warp as wp

    from sim.tryon.settle import load_kernels

    load_kernels("cpu")
    dm, dm_inv = rest_frames(uv[faces])
    return [wp.array(inv_mass.astype(np.float32), dtype=float), wp.array(faces.astype(np.int32), dtype=wp.int32),
            wp.array(dm.astype(np.float32), dtype=wp.mat22), wp.array(dm_inv.astype(np.float32), dtype=wp.mat22),
            LIMIT, COMPRESSION]


def _jacobi(x, args, n, passes, omega):
    import warp as wp

    from sim.tryon import kernels as K

    dx, count = wp.zeros(n, dtype=wp.vec3), wp.zeros(n, dtype=float)
    for _ in range(passes):
        wp.launch(K.limit_triangles_jacobi, dim=args[1].shape[0], inputs=[x, *args, dx, count])
        wp.launch(K.apply_average, dim=n, inputs=[x, dx, count, omega])


def _gauss_seidel(x, args, start, passes):
    import warp as wp

    from sim.tryon import kernels as K

    for _ in range(passes):
        for c in range(len(start) - 1):
            wp.launch(K.limit_triangles, dim=int(start[c + 1] - start[c]), inputs=[x, *args, int(start[c]), 1.0, 1.0])


@pytest.mark.parametrize("scale", [1.06, 0.94])
def test_jacobi_limit_brings_a_free_sheet_within_its_bounds(scale):
    """Where the bounds can all be met (a free sheet stretched or compressed by 6 %, a little sheared and
    waved), the averaged moves converge onto them, as the Gauss–Seidel limiter's do -- more slowly (here
    600 passes at ω = 1.5 still leave 1.05 %; Gauss–Seidel needs ~200)."""
    import warp as wp

    uv, faces, _ = _sheet()
    u, v = uv[:, 0], uv[:, 1]
    x0 = np.column_stack([scale * u + 0.02 * v, scale * v, 0.01 * np.sin(20 * u)])
    assert (np.abs(principal_stretches(x0, faces, uv[faces]) - 1) > 0.05).any()
    x = wp.array(x0.astype(np.float32), dtype=wp.vec3)
    _jacobi(x, _arrays(uv, faces, np.ones(len(uv))), len(uv), 2000, 1.5)
    sigma = principal_stretches(x.numpy().astype(np.float64), faces, uv[faces])
    assert sigma[:, 0].max() < 1 + LIMIT + 2e-4 and sigma[:, 1].min() > 1 - COMPRESSION - 2e-4


def test_jacobi_limit_shares_a_conflict_that_gauss_seidel_leaves_on_some_triangles():
    """Where the bounds cannot all be met (the sheet's two radial edges pinned 6 % farther apart than cut,
    so its mean stretch across is 6 % whatever the limiter does), the Jacobi mean spreads the excess
    evenly: its largest stretch stays near the mean, while Gauss–Seidel (each colour put exactly on its
    bounds in turn) piles it on the triangles it solved first. This is the mechanism the sixth round tried
    against the >2 % triangles (measured there: not enough, docs)."""
    import warp as wp

    uv, faces, start = _sheet()
    angle = np.arctan2(uv[:, 1], uv[:, 0])
    pinned = (np.abs(angle - angle.min()) < 1e-6) | (np.abs(angle - angle.max()) < 1e-6)
    assert pinned.sum() >= 10
    # stretch along the arcs by 6 %: the pinned edges carry it, the free vertices start from it too
    r, phi = np.hypot(uv[:, 0], uv[:, 1]), angle * 1.06 - angle.min() * 0.06
    x0 = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.zeros(len(uv))])
    args = _arrays(uv, faces, np.where(pinned, 0.0, 1.0))
    results = {}
    for name in ("jacobi", "gauss-seidel"):
        x = wp.array(x0.astype(np.float32), dtype=wp.vec3)
        if name == "jacobi":
            _jacobi(x, args, len(uv), 600, 1.0)
        else:
            _gauss_seidel(x, args, start, 600)
        results[name] = principal_stretches(x.numpy().astype(np.float64), faces, uv[faces])[:, 0] - 1.0
    jac, gs = results["jacobi"], results["gauss-seidel"]
    assert 0.05 < np.median(jac) < 0.07  # the conflict is real: the excess cannot go anywhere
    assert jac.max() < 1.25 * np.median(jac)
    assert gs.max() > 1.25 * jac.max()


def test_contact_aware_limit_moves_a_body_contact_corner_only_along_the_body():
    """A stretched triangle with one corner on the body (normal +z there) is put on its bounds by moving
    that corner only tangentially (infinite mass along the normal): its z is kept, the other corners take
    the normal part of the move; with no contact normal it moves like the plain limiter's corners."""
    import warp as wp

    from sim.tryon import kernels as K

    uv = np.array([[0.0, 0.0], [0.02, 0.0], [0.0, 0.02]])
    faces = np.array([[0, 1, 2]])
    args = _arrays(uv, faces, np.ones(3))
    # stretched by 5 % and tilted out of the body's tangent plane
    x0 = np.array([[0.0, 0.0, 0.0], [0.021, 0.0, 0.004], [0.0, 0.021, 0.006]])
    out = {}
    for name, normal in (("contact", [[0.0, 0.0, 1.0], [0, 0, 0], [0, 0, 0]]), ("none", np.zeros((3, 3)))):
        x = wp.array(x0.astype(np.float32), dtype=wp.vec3)
        wp.launch(K.limit_triangles_contact, dim=1,
                  inputs=[x, *args, 0, wp.array(np.asarray(normal, dtype=np.float32), dtype=wp.vec3), 1e4, 0])
        out[name] = x.numpy().astype(np.float64)
        sigma = principal_stretches(out[name], faces, uv[faces])
        assert sigma.max() < 1 + LIMIT + 1e-4
    assert abs(out["contact"][0, 2] - x0[0, 2]) < 1e-6  # under 1 µm along the normal
    assert abs(out["none"][0, 2] - x0[0, 2]) > 3e-5  # the plain translation moves it ~0.1 mm along it
    assert np.linalg.norm(out["contact"][0, :2] - x0[0, :2]) > 1e-5  # but it does move, along the body


@pytest.mark.parametrize("options", [{"jacobi_passes": 0}, {"jacobi_relaxation": 2.5}, {"jacobi_relaxation": 0.0}])
def test_settle_refuses_a_jacobi_limiter_that_cannot_converge(options):
    """No pass, or an over-relaxation of 2 or more (the averaged moves then overshoot without bound), is a
    clear error, not a silently unlimited or diverging settle."""
    from sim.params import ClothParams
    from sim.tryon.body import make_body
    from sim.tryon.garment import make_garment
    from sim.tryon.model import build_model
    from sim.tryon.settle import settle

    body = make_body(None)
    garment = make_garment("a-line", body, length=0.2, spacing=0.06)
    model = build_model(garment, ClothParams.from_bending_length(0.02))
    with pytest.raises(ValueError, match="Jacobi"):
        settle(model, garment, body, max_steps=0, strain_limiting="jacobi", **options)
