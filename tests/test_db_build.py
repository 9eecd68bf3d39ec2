"""The expert-database build: numpy-only GPU batch, npz ingest, Dask build, ``workbench db`` CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sim.fitting.capture import FIT_LEVELS_Z_M
from sim.fitting.plan import make_plan, write_plan

SPACING = 0.02  # coarse: these tests check the plumbing, not the physics


@pytest.fixture(scope="module")
def tiny_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    plan = make_plan(2, seeds_per_set=2, seed=3, spacing_m=SPACING, max_steps=6000)
    path = folder / "plan.json"
    write_plan(plan, path)
    return path, plan


def test_gpu_batch_needs_only_numpy_and_warp(tiny_plan, tmp_path):
    path, plan = tiny_plan
    out = tmp_path / "batch.npz"
    # block the packages the bare GPU box lacks: the batch must not import them
    code = ("import sys\n"
            "for m in ('trimesh', 'scipy', 'dask', 'distributed', 'shapely', 'cv2', 'matplotlib'):\n"
            "    sys.modules[m] = None\n"
            "from sim.fitting.gpu_batch import main\n"
            f"raise SystemExit(main([{str(path)!r}, {str(out)!r}, '--device', 'cpu']))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    with np.load(out) as data:
        assert data["vertices"].shape[0] == 4 and data["vertices"].dtype == np.float32
        assert data["vertices"].shape[2] == 3 and data["faces"].shape[1] == 3
        assert list(data["ids"]) == [t["id"] for t in plan["tasks"]]
        assert data["converged"].all() and not data["failed"].any()
        # the drapes hang below the pedestal top, inside the sample radius
        assert data["vertices"][..., 2].min() < -0.02 and data["vertices"][..., 2].max() < 1e-3


def test_ingest_writes_a_database_that_lookups_read(tiny_plan, tmp_path, cli):
    path, plan = tiny_plan
    npz = tmp_path / "batch.npz"
    res = subprocess.run([sys.executable, "-m", "sim.fitting.gpu_batch", str(path), str(npz), "--stop", "3"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    db = tmp_path / "db.sqlite"
    res = cli("db", "ingest", str(path), str(npz), "--out", str(db), "--json", "-")
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout)["stored"] == 3
    info = json.loads(cli("db", "info", str(db)).stdout)
    assert info["drapes"] == 3 and info["meta"]["levels_z_m"] == list(FIT_LEVELS_Z_M)
    assert info["meta"]["spacing_m"] == SPACING
    from sim.fitting.expert_db import ExpertDatabase

    with ExpertDatabase(db) as opened:
        rows = opened.drapes()
        assert all(len(r.levels) == len(FIT_LEVELS_Z_M) for r in rows)
        assert all(5 < r.dc_percent < 95 and r.nodes >= 3 for r in rows)
        # a stored drape finds itself first
        assert opened.lookup_knn(rows[1].levels)[0].id == rows[1].id
    # ingesting again into the same file without --append is refused
    again = cli("db", "ingest", str(path), str(npz), "--out", str(db))
    assert again.returncode == 2 and "exists" in again.stderr
    # the database records the simulator model, and a batch of another model must not join it
    from sim.params import model_settings

    assert info["meta"]["model"] == model_settings()
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    assert json.loads(str(arrays["model"])) == model_settings()
    arrays["model"] = np.array(json.dumps({**model_settings(), "bend_form": "chord"}))
    other = tmp_path / "other.npz"
    np.savez(other, **arrays)
    mixed = cli("db", "ingest", str(path), str(other), "--out", str(db), "--append")
    assert mixed.returncode == 2 and "must not mix" in mixed.stderr and "Traceback" not in mixed.stderr
    with ExpertDatabase(db) as opened:
        assert len(opened) == 3  # nothing of the refused batch was stored


def test_a_database_of_another_model_is_flagged_and_not_extended(tiny_plan, tmp_path, cli):
    from sim.fitting.expert_db import ExpertDatabase, model_mismatch
    from sim.params import model_settings

    assert model_mismatch({"model": model_settings()}) is None
    assert "does not record" in model_mismatch({})
    other = {**model_settings(), "shear_model": "springs"}
    assert "another simulator" in model_mismatch({"model": other})
    # a database simulated before the seed field was scaled at the sample edge (session 14) records no scaling
    grid_scaled = {k: v for k, v in model_settings().items() if k != "perturbation_scale"}
    assert "another simulator" in model_mismatch({"model": grid_scaled})
    db = tmp_path / "old.sqlite"
    with ExpertDatabase(db, create=True) as opened:
        opened.set_meta("model", other)
    path, _ = tiny_plan
    # refused before any batch is read
    res = cli("db", "ingest", str(path), str(tmp_path / "never_read.npz"), "--out", str(db), "--append")
    assert res.returncode == 2 and "must not mix" in res.stderr


@pytest.mark.slow
def test_dask_build_on_a_local_cluster(tiny_plan, tmp_path, cli):
    path, plan = tiny_plan
    db = tmp_path / "dask.sqlite"
    res = cli("db", "build", "--plan", str(path), "--out", str(db), "--batch-size", "2", "--workers", "1",
              "--json", "-")
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads(res.stdout)
    assert summary["stored"] == 4 and summary["drapes_in_database"] == 4


def test_db_bad_input(tmp_path, cli):
    res = cli("db", "info", str(tmp_path / "missing.sqlite"))
    assert res.returncode == 2 and res.stderr.startswith("error:") and "Traceback" not in res.stderr
    bad = tmp_path / "plan.json"
    bad.write_text("{}")
    res = cli("db", "ingest", str(bad), str(tmp_path / "x.npz"), "--out", str(tmp_path / "x.sqlite"))
    assert res.returncode == 2 and "not a database plan" in res.stderr


def test_shipped_database_is_usable(cli):
    from sim.fitting.expert_db import DEFAULT_DATABASE

    assert DEFAULT_DATABASE.is_file() and DEFAULT_DATABASE.stat().st_size < 10e6
    info = json.loads(cli("db", "info").stdout)
    assert info["converged"] >= 150
    assert info["bending_length_m"]["min"] < 0.009 and info["bending_length_m"]["max"] > 0.035
    assert info["bending_ratio"]["max"] > 3.0
    # simulated with the model this code simulates with: a changed default needs a rebuilt database
    from sim.params import model_settings

    assert info["meta"]["model"] == model_settings()


def test_two_readers_can_open_the_database_at_once(tmp_path):
    """A fit keeps the database open while it measures its captures; a second fit meanwhile must not find
    it locked (an uncommitted schema INSERT used to hold a write lock for the connection's lifetime)."""
    from sim.fitting.expert_db import ExpertDatabase

    path = tmp_path / "db.sqlite"
    ExpertDatabase(path, create=True).close()
    with ExpertDatabase(path) as first:
        first.meta()
        with ExpertDatabase(path) as second:  # raised "database is locked" after sqlite's 5 s timeout
            assert second.meta()["schema_version"] == first.meta()["schema_version"]
            assert len(second) == 0
