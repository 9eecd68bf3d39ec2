"""Split a gpu_batch npz into N npz of consecutive drapes, so that N processes can measure them in parallel.

    python benchmarks/gpu/split_npz.py IN.npz N OUT_PREFIX     # writes OUT_PREFIX0.npz ... OUT_PREFIX{N-1}.npz
"""

from __future__ import annotations

import sys

import numpy as np

PER_DRAPE = ("ids", "seeds", "vertices", "converged", "failed", "steps")


def split(path: str, n: int, prefix: str) -> list[str]:
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    count = len(arrays["ids"])
    outs = []
    for k, idx in enumerate(np.array_split(np.arange(count), n)):
        part = {key: (value[idx] if key in PER_DRAPE else value) for key, value in arrays.items()}
        outs.append(f"{prefix}{k}.npz")
        np.savez(outs[-1], **part)
    return outs


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    print("\n".join(split(sys.argv[1], int(sys.argv[2]), sys.argv[3])))
