"""The real-fabric collector (sim.discovery.real_table) on a committed real result: verdict, evidence, timing."""

import json
from pathlib import Path

from sim.discovery import real_table

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "discover_real_fabrics"


def test_collects_verdict_evidence_timing_and_comparison(tmp_path):
    src = RESULTS / "fabric_01.json"
    r = json.loads(src.read_text())
    t = real_table.read_time(RESULTS / "fabric_01.time")
    assert t["cpu_s"] > 1 and t["wall_s"] > 1
    prev = tmp_path / "prev.json"
    prev.write_text(json.dumps({"fabric_01": {"verdict": {"cause": "none", "params": {}},
                                              "baseline": {"bending_length_m": 0.02}}}))
    out_json, out_md = tmp_path / "all.json", tmp_path / "all.md"
    assert real_table.main([str(out_json), str(out_md), str(src), "--times", str(RESULTS), "--previous", str(prev),
                            "--previous-label", "session 3"]) == 0
    md = out_md.read_text()
    collected = json.loads(out_json.read_text())["fabric_01"]
    assert "residual_spectrum" not in collected and collected["timing"] == t
    evidence = md.split("## Evidence per fabric")[1].split("## Against")[0]
    row = next(line for line in evidence.splitlines() if line.startswith("| fabric_01 |"))
    k2 = r["locking"]["2"]
    assert f"{k2['rayleigh_rbar']:.2f} / {k2['rayleigh_p']:.0e}" in row  # the 2nd harmonic's locking
    assert f"{t['cpu_s']:.0f} | {t['wall_s']:.0f} |" in row
    mt = r["baseline"]["profile"]["misfit_test"]  # the base-misfit rule's evidence (eighth session on)
    assert f"{mt['held_out_rms_mm']:.2f} / {mt['noise_rms_mm']:.2f}, p {mt['p_value']:.0e}" in row
    assert "## Against the previous run (session 3)" in md
    assert f"| fabric_01 | none () | - | {r['verdict']['cause']} (" in md
    assert "20.0 -> " in md


def test_missing_time_file_is_no_timing(tmp_path):
    assert real_table.read_time(tmp_path / "nothing.time") == {}
