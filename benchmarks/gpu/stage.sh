#!/usr/bin/env bash
# Here (not on the device): download the cp312 wheels and split them into .gpuwhl1..N (28 MB each, git-ignored: each call carries the 29 MB tree plus one piece within 64 MiB),
# with the MD5 and install_bundle.sh in .gpuwhl1; copy the real data to .gpudata for the `fit` call.
set -euo pipefail
W=$(mktemp -d)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 -d "$W" \
  warp-lang==1.20.1 trimesh==5.2.5 shapely newton 2>/dev/null
tar cf "$W/bundle.tar" -C "$W" $(cd "$W" && ls *.whl)
rm -rf .gpuwhl* && (cd "$W" && split -b "${PIECE_MB:-28}M" -d -a 1 bundle.tar bpart)
k=1
for p in $(ls "$W"/bpart* | sort -V); do mkdir -p .gpuwhl$k && mv "$p" .gpuwhl$k/; k=$((k + 1)); done
md5sum "$W/bundle.tar" | cut -d' ' -f1 > .gpuwhl1/MD5
cp benchmarks/gpu/install_bundle.sh .gpuwhl1/install.sh
rm -rf .gpudata && mkdir -p .gpudata && cp -r ../shared/data/cusick_bdp .gpudata/
grep -qx '.gpuwhl\*' .git/info/exclude 2>/dev/null || printf '.gpuwhl*\n.gpudata\n' >> .git/info/exclude
rm -rf "$W"; ls -d .gpuwhl* .gpudata; du -sh .gpuwhl* .gpudata
