"""Single-drape CPU time of the slowest seeds of the default (cell + angle) and the earlier (springs + chord)
model, interleaved repeats (issue #3 goal B: one drape in < 2 s, every seed).

    PYTHONPATH=. python benchmarks/sim_slowest_seeds.py OUT.json

The seeds are the slowest of the 36-drape study (c = 1.2 / 2 / 3 cm x seeds 0-11, 6 mm) in
benchmarks/results/adopt8t_tail_damping.json: cell + angle c = 2 cm seeds 9 and 10 (16400 and 15400 steps),
springs + chord c = 2 cm seed 9 and c = 3 cm seed 8 (14400 and 14200 steps).
"""
import json, os, sys, time
from sim.drape import simulate_drapes
from sim.params import ClothParams

cases = [("cell+angle", dict(shear_model="cell", bend_form="angle"), 0.02, 9),
         ("cell+angle", dict(shear_model="cell", bend_form="angle"), 0.02, 10),
         ("springs+chord", dict(shear_model="springs", bend_form="chord"), 0.02, 9),
         ("springs+chord", dict(shear_model="springs", bend_form="chord"), 0.03, 8)]
simulate_drapes([ClothParams.from_bending_length(0.02)], [0], max_steps=400, measure_meshes=False,
                raise_on_failure=False)  # warm-up: Warp's kernel load
rows = []
for rep in range(3):
    for name, kw, c, seed in cases:
        p = ClothParams.from_bending_length(c, **kw)
        load = os.getloadavg()[0]
        t0, w0 = time.process_time(), time.perf_counter()
        b = simulate_drapes([p], [seed], measure_meshes=False)
        rows.append(dict(model=name, c=c, seed=seed, rep=rep, steps=b.drapes[0].steps,
                         cpu_s=time.process_time() - t0, wall_s=time.perf_counter() - w0, load=load))
        print(rows[-1], flush=True)
json.dump(rows, open(sys.argv[1], "w"), indent=1)
