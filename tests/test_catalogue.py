"""The SQLite scan catalogue."""

from __future__ import annotations

import sqlite3

from scanner_io import scanfolder as sf
from workbench.catalogue import Catalogue, default_path


def record(scan_id="s1", statuses=("captured", "pending"), status="interrupted", sample="wool"):
    return {"id": scan_id, "created": "2026-01-01T00:00:00+00:00", "updated": "2026-01-01T00:01:00+00:00",
            "status": status, "sample": {"name": sample}, "rig": {"name": "virtual"},
            "frame": {"kind": "serial", "port": "/dev/pts/3"},
            "levels": [{"index": k, "z_m": -0.01 * (k + 1), "status": s, "captured_at": None}
                       for k, s in enumerate(statuses)]}


def test_record_update_and_query(tmp_path):
    with Catalogue(tmp_path / "c.sqlite") as cat:
        cat.record(tmp_path / "a", record())
        row = cat.get("s1")
        assert row["status"] == "interrupted" and row["levels_total"] == 2 and row["levels_captured"] == 1
        assert [lv["status"] for lv in row["levels"]] == ["captured", "pending"]
        cat.record(tmp_path / "a", record(statuses=("captured", "captured"), status="processed"),
                   metrics={"captures": [{"dc_percent": 41.5}]})
        row = cat.get("s1")
        assert row["levels_captured"] == 2 and row["metrics"]["captures"][0]["dc_percent"] == 41.5
        cat.record(tmp_path / "a", record(statuses=("captured", "captured"), status="processed"))
        assert cat.get("s1")["metrics"] is not None          # an update without metrics keeps them
        cat.record(tmp_path / "b", record("s2", sample="cotton"))
        assert {r["id"] for r in cat.scans()} == {"s1", "s2"}
        assert [r["id"] for r in cat.scans(sample="cotton")] == ["s2"]
        cat.remove("s2")
        assert cat.get("s2") is None
        assert cat.get("missing") is None


def test_sync_from_folder_repairs_a_stale_row(tmp_path):
    folder = tmp_path / "scan"
    rec = record()
    sf.write_scan_json(folder, rec)
    with Catalogue(tmp_path / "c.sqlite") as cat:
        cat.sync(folder)
        assert cat.get("s1")["levels_captured"] == 1
        rec["levels"][1]["status"] = "captured"        # the folder moved on without the catalogue
        sf.write_scan_json(folder, rec)
        cat.sync(folder)
        assert cat.get("s1")["levels_captured"] == 2


def test_concurrent_reader_sees_committed_rows(tmp_path):
    path = tmp_path / "c.sqlite"
    with Catalogue(path) as writer:
        writer.record(tmp_path, record())
        reader = sqlite3.connect(path)
        assert reader.execute("SELECT levels_captured FROM scans").fetchone() == (1,)
        writer.record(tmp_path, record(statuses=("captured", "captured")))
        assert reader.execute("SELECT levels_captured FROM scans").fetchone() == (2,)
        reader.close()


def test_default_path_env(monkeypatch, tmp_path):
    monkeypatch.setenv("WORKBENCH_CATALOGUE", str(tmp_path / "x.sqlite"))
    assert default_path() == tmp_path / "x.sqlite"


def test_list_scans_entries(tmp_path):
    with Catalogue(tmp_path / "c.sqlite") as cat:
        cat.record(tmp_path / "a", record())
        (entry,) = cat.list_scans()
        assert entry.id == "s1" and entry.path == str((tmp_path / "a").resolve())
        assert "wool" in entry.label and "1/2 levels" in entry.label
