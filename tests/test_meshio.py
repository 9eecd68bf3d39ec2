"""Mesh and sample-set input: real files load; bad input gives InputError (API) and exit 2 (CLI)."""

import contextlib
import io
import json
import warnings

import numpy as np
import pytest
import trimesh

from scanner_io.errors import InputError
from scanner_io.meshio import SampleMeta, check_drape_mesh, load_mesh, load_sample_set, mesh_from_arrays
from workbench.cli import main


@pytest.fixture(scope="module")
def real_mesh(shared_data):
    return load_mesh(shared_data / "cusick_bdp" / "obj" / "Fabric_1_Sample_1_Capture_1.obj")


def test_real_obj_and_npz_load(shared_data, real_mesh):
    assert len(real_mesh.vertices) == 2699 and len(real_mesh.faces) == 5226
    assert np.asarray(real_mesh.vertices)[:, 2].max() == pytest.approx(0.0, abs=1e-6)
    ss = load_sample_set(shared_data / "cusick_bdp" / "fabric_03.npz")
    assert len(ss) == 48
    assert ss.captures[0].name == "Fabric_3_Sample_1_Capture_1.obj"
    # the OBJ file and the npz hold the same capture
    obj3 = load_mesh(shared_data / "cusick_bdp" / "obj" / "Fabric_3_Sample_1_Capture_1.obj")
    assert np.allclose(obj3.vertices, ss.captures[0].mesh.vertices, atol=1e-6)
    # real oddities pass the frame check: a fold that turns up 21 mm above the pedestal plane (fabric 8),
    # stiff cloth lying nearly flat beyond the rim (fabric 6), fan-and-strip meshes (fabric 9)
    for fabric in ("fabric_06.npz", "fabric_08.npz", "fabric_09.npz"):
        assert len(load_sample_set(shared_data / "cusick_bdp" / fabric)) == 48


@pytest.mark.parametrize("suffix", ["ply", "stl", "glb", "obj"])
def test_formats_round_trip(tmp_path, real_mesh, suffix):
    path = tmp_path / f"drape.{suffix}"
    data = real_mesh.export(file_type=suffix)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    back = load_mesh(path)
    assert back.area == pytest.approx(real_mesh.area, rel=1e-5)


def test_sample_set_folder_reads_meta(tmp_path, real_mesh):
    for k in range(2):
        (tmp_path / f"c{k}.ply").write_bytes(real_mesh.export(file_type="ply"))
    (tmp_path / "meta.json").write_text(json.dumps({"areal_density_kg_m2": None, "warp_angle_deg": 45}))
    ss = load_sample_set(tmp_path)
    assert [c.name for c in ss.captures] == ["c0", "c1"]
    assert ss.meta.areal_density_kg_m2 is None and ss.meta.warp_angle_deg == 45.0
    assert ss.meta.sample_diameter_m == 0.30


def transformed(mesh, scale=1.0, offset=(0, 0, 0)):
    return mesh_from_arrays(np.asarray(mesh.vertices) * scale + np.asarray(offset), mesh.faces)


def broken_meshes(real):
    v, f = np.asarray(real.vertices), np.asarray(real.faces)
    nan = v.copy()
    nan[5] = np.nan
    extra = len(v)
    # a flap glued onto an existing edge: that edge now has three triangles
    e0, e1 = f[0, 0], f[0, 1]
    flap_v = np.vstack([v, (v[e0] + v[e1]) / 2 + [0, 0, 0.01]])
    flap_f = np.vstack([f, [e0, e1, extra]])
    # a stray fragment: one triangle away from the sheet
    stray_v = np.vstack([v, [[0.12, 0.0, -0.03], [0.121, 0.0, -0.03], [0.12, 0.001, -0.03]]])
    stray_f = np.vstack([f, [[extra, extra + 1, extra + 2]]])
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.12)
    sphere.apply_translation([0, 0, -0.12])
    return {
        "empty": (trimesh.Trimesh(), "empty"),
        "nan": (mesh_from_arrays(nan, f), "NaN"),
        "millimetres": (transformed(real, 1000.0), "millimetres"),
        "off_centre": (transformed(real, 1.0, (0.03, 0.0, 0.0)), "pedestal axis|centred"),
        "top_not_zero": (transformed(real, 1.0, (0.0, 0.0, 0.02)), "z = 0"),
        "upside_down": (mesh_from_arrays(v * [1, 1, -1], f), "hangs upwards"),
        "non_manifold": (mesh_from_arrays(flap_v, flap_f), "non-manifold"),
        "pieces": (mesh_from_arrays(stray_v, stray_f), "separate pieces"),
        "closed_solid": (sphere, "closed"),
    }


@pytest.mark.parametrize("case", ["empty", "nan", "millimetres", "off_centre", "top_not_zero", "upside_down",
                                  "non_manifold",
                                  "pieces", "closed_solid"])
def test_bad_meshes_are_refused_with_a_reason(real_mesh, case):
    mesh, message = broken_meshes(real_mesh)[case]
    with pytest.raises(InputError, match=message):
        check_drape_mesh(mesh, SampleMeta(), name=case)


def test_bad_meta_json(tmp_path, real_mesh):
    (tmp_path / "c0.ply").write_bytes(real_mesh.export(file_type="ply"))
    with pytest.raises(InputError, match="needs a meta.json"):
        load_sample_set(tmp_path)
    for text, message in [("{not json", "not valid JSON"), ('{"sample_diameter_m": "big"}', "finite number"),
                          ('{"sample_diametre_m": 0.3}', "unknown field"),
                          ('{"pedestal_diameter_m": 0.4}', "pedestal_diameter_m < sample_diameter_m"),
                          ("[1, 2]", "JSON object"), ('{"sample_diameter_m": 300}', "not in metres")]:
        (tmp_path / "meta.json").write_text(text)
        with pytest.raises(InputError, match=message):
            load_sample_set(tmp_path)


def test_cli_bad_input_exits_2_with_one_line(tmp_path, real_mesh, cli):
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat nonsense\n\x00\x01\x02")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    mm = tmp_path / "mm.ply"
    mm.write_bytes(transformed(real_mesh, 1000.0).export(file_type="ply"))
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "c0.ply").write_bytes(real_mesh.export(file_type="ply"))
    (folder / "meta.json").write_text("{broken")
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 0.1 0 nan\nv 0 0.1 -0.01\nf 1 2 3\n")
    flap = tmp_path / "flap.ply"
    flap.write_bytes(broken_meshes(real_mesh)["non_manifold"][0].export(file_type="ply"))
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "c0.ply").write_bytes(real_mesh.export(file_type="ply"))
    cases = [(garbage, "garbage.ply"), (empty, "empty.obj"), (mm, "millimetres"), (folder, "meta.json"),
             (tmp_path / "missing.ply", "does not exist"), (nan, "NaN"), (flap, "non-manifold"),
             (bare, "needs a meta.json")]
    # three in a real subprocess (the contract as other tools see it), the rest through the same main()
    for target, needle in cases[:3]:
        proc = cli("measure", str(target), "--json", "-")
        assert proc.returncode == 2, (target, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], proc.stderr
        assert "Traceback" not in proc.stderr and proc.stdout == ""
    for target, needle in cases[3:]:
        err = io.StringIO()
        with contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning would be a second line on stderr
            code = main(["measure", str(target), "--json", "-"])
        lines = err.getvalue().strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], err.getvalue()
