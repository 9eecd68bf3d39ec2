#!/usr/bin/env bash
# One lent-GPU session of the drape workbench (numpy + warp + the staged wheels; see benchmarks/gpu/README.md).
#   bash benchmarks/gpu/session.sh db     # re-simulate the expert database and measure it in parallel
#   bash benchmarks/gpu/session.sh fit    # fit the 10 real fabrics on CUDA (carry .gpudata), timed
#   bash benchmarks/gpu/session.sh bench  # simulator benchmark (with Newton) and the try-on benchmark on CUDA
#   bash benchmarks/gpu/session.sh kernels  # step-kernel layouts x Warp compile options, and drape statistics
# Writes into $OUT. Expects the staged bundle installed in /tmp/site (benchmarks/gpu/README.md).
set -euo pipefail
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" /tmp/work
export PYTHONPATH=/tmp/site:$PWD
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
case "$1" in
db)
  python3 -m workbench db plan --out /tmp/work/plan.json --sets 366 --seeds-per-set 3
  t0=$(date +%s)
  for k in 0 1 2; do  # three CUDA launches of 366 drapes, as the shipped database was built
    python3 -m sim.fitting.gpu_batch /tmp/work/plan.json /tmp/work/gpu$k.npz --device cuda \
      --start $((k * 366)) --stop $(((k + 1) * 366)) 2>>"$OUT/log.txt"
  done
  t1=$(date +%s)
  for k in 0 1 2; do python3 benchmarks/gpu/split_npz.py /tmp/work/gpu$k.npz 5 /tmp/work/part${k}_ >/dev/null; done
  for f in /tmp/work/part*_*.npz; do  # measuring is CPU work: one process per piece (15 on 16 cores)
    python3 -m workbench db ingest /tmp/work/plan.json "$f" --out "${f%.npz}.sqlite" >/dev/null 2>>/tmp/work/ingest.log &
  done
  wait
  t2=$(date +%s)
  python3 benchmarks/gpu/merge_db.py /tmp/work/expert_db.sqlite $(ls /tmp/work/part*_*.sqlite | sort -V)
  cp /tmp/work/expert_db.sqlite "$OUT/expert_db.sqlite" && cp /tmp/work/expert_db.sqlite assets/expert_db.sqlite
  echo "{\"simulate_s\": $((t1 - t0)), \"ingest_s\": $((t2 - t1))}" > "$OUT/db_times.json"
  python3 -m workbench db info > "$OUT/db_info.json"
  ;;
fit)  # after `db` on the same machine (it fits with the rebuilt assets/expert_db.sqlite)
  python3 benchmarks/gpu/fit_timing.py --device cuda --data .gpudata/cusick_bdp --json "$OUT/fit_cuda.json" 2>>"$OUT/log.txt"
  ;;
kernels)
  python3 benchmarks/gpu/kernel_options.py --device cuda --json "$OUT/kernel_options.json" 2>>"$OUT/log.txt"
  ;;
bench)
  python3 -m workbench.bench.sim --device cuda --json "$OUT/sim_cuda.json" 2>>"$OUT/log.txt"
  if python3 -c "import workbench.bench.tryon" 2>/dev/null; then
    python3 -m workbench.bench.tryon --device cuda --json "$OUT/tryon_cuda.json" 2>>"$OUT/log.txt"
  fi
  ;;
esac
