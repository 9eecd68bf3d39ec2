"""Building the expert database: simulate a plan as Dask distributed tasks, measure, write SQLite.

Each Dask task is one batch of plan tasks (many cloths in one Warp launch, CPU or GPU) and returns the
measured capture dicts; only the client writes the SQLite file, so workers need no shared file system.
The cluster is a ``distributed.LocalCluster`` by default, or any running scheduler (``scheduler=ADDR``,
e.g. ``tcp://10.0.0.5:8786``, whose workers have this package installed). Dask schedules, retries and
spreads the batches; we do not.

For a GPU box without trimesh/scipy/dask, the same split runs by hand: ``python -m sim.fitting.gpu_batch``
writes the meshes to an npz there, and :func:`ingest_npz` measures them here.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from scanner_io.errors import InputError


def stored_params(task_params: dict, spacing: float) -> dict:
    """The parameter JSON stored per drape: the plan's ClothParams fields plus derived, named values."""
    from sim.params import ClothParams

    p = ClothParams(**task_params)
    return {**task_params, "bending_length_m": p.bending_length, "spacing_m": float(spacing)}


def measure_vertices(vertices: np.ndarray, faces: np.ndarray, plan: dict, params: dict, name: str) -> dict:
    """Measure one simulated equilibrium mesh at the plan's levels."""
    from scanner_io.meshio import SampleMeta, mesh_from_arrays
    from sim.fitting.capture import measure_at_levels

    meta = SampleMeta(sample_diameter_m=params.get("sample_diameter", 0.30),
                      pedestal_diameter_m=params.get("pedestal_diameter", 0.18),
                      areal_density_kg_m2=params.get("areal_density", 0.2), warp_angle_deg=0.0)
    return measure_at_levels(mesh_from_arrays(vertices, faces), meta, plan["levels_z_m"], plan["order"], name=name,
                             check=False)


def rows_from_arrays(arrays: dict, plan: dict) -> list[tuple]:
    """(params, seed, measurement, converged) rows for :meth:`ExpertDatabase.add`; failed drapes are dropped."""
    by_id = {int(t["id"]): t for t in plan["tasks"]}
    rows = []
    for k, task_id in enumerate(np.asarray(arrays["ids"]).tolist()):
        if bool(arrays["failed"][k]):
            continue
        task = by_id[int(task_id)]
        params = stored_params(task["params"], plan["spacing_m"])
        m = measure_vertices(np.asarray(arrays["vertices"][k], dtype=float), np.asarray(arrays["faces"]), plan,
                             task["params"], f"plan{task_id}")
        rows.append((params, int(arrays["seeds"][k]), m, bool(arrays["converged"][k])))
    return rows


def simulate_and_measure(tasks: list[dict], plan: dict, device: str = "cpu", threads: int | None = None) -> list[tuple]:
    """One Dask task: simulate a batch of plan tasks in one launch (on ``threads`` CPU threads; None: the worker
    machine's default, :func:`sim.batch.cpu_threads`) and measure them."""
    import contextlib

    from sim.fitting.gpu_batch import simulate_tasks

    # Warp logs to stdout; on a worker that is the client's stdout, where the JSON result may go
    with contextlib.redirect_stdout(sys.stderr):
        arrays = simulate_tasks(tasks, float(plan["spacing_m"]), device, plan.get("max_steps"), threads=threads)
        return rows_from_arrays(arrays, plan)


def _open_db(out: str | Path, plan: dict, append: bool):
    from sim.fitting.expert_db import ExpertDatabase

    out = Path(out)
    if out.exists() and not append:
        raise InputError(f"{out} exists; remove it first or pass --append to add to it")
    out.parent.mkdir(parents=True, exist_ok=True)  # as every other output of the CLI (scanner_io.atomic)
    db = ExpertDatabase(out, create=True)
    meta = db.meta()
    if "levels_z_m" in meta and np.max(np.abs(np.subtract(meta["levels_z_m"], plan["levels_z_m"]))) > 1e-9:
        db.close()
        raise InputError(f"{out} was built at other levels ({meta['levels_z_m']}); it cannot take this plan")
    from sim.params import model_settings

    if "model" in meta and meta["model"] != model_settings():
        db.close()
        raise InputError(f"{out} was simulated with the model {meta['model']}; this code simulates with "
                         f"{model_settings()}, and one database must not mix them")
    for key in ("levels_z_m", "order", "spacing_m", "max_steps"):
        db.set_meta(key, plan[key])
    db.set_meta("model", model_settings())  # the tasks are simulated with ClothParams' model defaults
    return db


def build_database(plan: dict, out: str | Path, scheduler: str | None = None, workers: int = 1,
                   batch_size: int = 8, device: str = "cpu", append: bool = False, progress: bool = True) -> dict:
    """Simulate every task of ``plan`` on a Dask cluster and write the SQLite database ``out``."""
    from distributed import Client, LocalCluster, as_completed

    tasks = plan["tasks"]
    if not tasks:
        raise InputError("the plan has no tasks")
    if batch_size < 1 or workers < 1:
        raise InputError("--batch-size and --workers must be at least 1")
    db = _open_db(out, plan, append)
    t0 = time.perf_counter()
    cluster = None
    threads = None  # a real cluster's workers use their own machines' cores
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=30)
            except OSError as exc:
                raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        else:
            # processes, one Dask thread each; each process spreads its batches over its share of this machine's cores
            # (sim.batch), so that W workers do not start W x cores stepping threads
            from sim.batch import cpu_threads

            threads = max(1, cpu_threads() // workers)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        batches = [tasks[i:i + batch_size] for i in range(0, len(tasks), batch_size)]
        futures = [client.submit(simulate_and_measure, b, plan, device, threads, pure=False) for b in batches]
        done = stored = unconverged = 0
        for future in as_completed(futures):
            rows = future.result()
            for params, seed, m, converged in rows:
                db.add(params, seed, m, converged)
                stored += 1
                unconverged += not converged
            done += 1
            if progress:
                sys.stderr.write(f"db build: batch {done}/{len(batches)}, {stored} drapes stored, "
                                 f"{time.perf_counter() - t0:.0f} s\n")
        client.close()
    finally:
        if cluster is not None:
            cluster.close()
        total = len(db)
        db.set_meta("built_seconds", time.perf_counter() - t0)
        db.close()
    return {"database": str(out), "tasks": len(tasks), "stored": stored, "unconverged": unconverged,
            "failed": len(tasks) - stored, "drapes_in_database": total, "seconds": time.perf_counter() - t0}


def ingest_npz(npz_paths: list[str | Path], plan: dict, out: str | Path, append: bool = False,
               progress: bool = True) -> dict:
    """Measure the meshes of ``gpu_batch`` npz files and write them into the database ``out``."""
    db = _open_db(out, plan, append)
    t0 = time.perf_counter()
    stored = seen = 0
    try:
        for path in npz_paths:
            try:
                with np.load(path, allow_pickle=False) as data:
                    arrays = {k: data[k] for k in ("ids", "seeds", "vertices", "faces", "converged", "failed")}
                    spacing = float(data["spacing_m"])
                    model = json.loads(str(data["model"])) if "model" in data.files else None
            except (OSError, KeyError, ValueError) as exc:
                raise InputError(f"{path} is not a gpu_batch npz ({exc})") from None
            if model is None:
                sys.stderr.write(f"db ingest: {path} does not record its simulator model (made before models were "
                                 f"recorded); taken as this code's {db.meta()['model']}\n")
            elif model != db.meta()["model"]:
                raise InputError(f"{path} was simulated with the model {model}, the database holds "
                                 f"{db.meta()['model']}; one database must not mix them")
            if abs(spacing - float(plan["spacing_m"])) > 1e-12:
                raise InputError(f"{path} was simulated at spacing {spacing} m, the plan says {plan['spacing_m']} m")
            for k in range(0, len(arrays["ids"]), 16):
                chunk = {key: value[k:k + 16] if key != "faces" else value for key, value in arrays.items()}
                for params, seed, m, converged in rows_from_arrays(chunk, plan):
                    db.add(params, seed, m, converged)
                    stored += 1
                seen += len(chunk["ids"])
                if progress:
                    sys.stderr.write(f"db ingest: {seen} meshes measured, {stored} stored, "
                                     f"{time.perf_counter() - t0:.0f} s\n")
        total = len(db)
    finally:
        db.close()
    return {"database": str(out), "meshes": seen, "stored": stored, "drapes_in_database": total,
            "seconds": time.perf_counter() - t0}
