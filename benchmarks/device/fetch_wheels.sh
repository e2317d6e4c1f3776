#!/bin/bash
# Download, on a machine that reaches the package index, the wheels that the GPU machine lacks (its image has
# PyTorch, numpy, scipy, matplotlib, pyyaml, pytest, cloudpickle, but not SB3, gymnasium, PettingZoo or SuperSuit)
# for its Python 3.12 on x86-64, into .whl/ (ignored by git). Then run gpu_check.sh there with .whl carried.
# The versions are the ones this repository's tests ran with (docs/versions.md); change them together.
set -euo pipefail
cd "$(dirname "$0")/../.."
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo /.whl/ >> .git/info/exclude
mkdir -p .whl
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl \
  stable-baselines3==2.9.2 sb3-contrib==2.9.2 gymnasium==1.4.0 farama-notifications==0.0.6 \
  pettingzoo==1.28.0 supersuit==3.11.0 tinyscaler==1.2.8
ls -l .whl
du -sh .whl
