#!/usr/bin/env bash
# The persistent compilation cache: first vs second run of pfjax train / track / demo (BENCHMARKS.md
# "Compilation cache"). Run from anywhere with pfjax installed: bash experiments/compile_cache.sh
set -u
W=$(mktemp -d); export PFJAX_COMPILE_CACHE=$W/jaxcache; export PFJAX_CACHE_DIR=$W/img
cd $W
python -m pfjax world --out world --scenes 1 --val-scenes 1 --samples 6 --resolution 200x112 --quiet
t() { local s=$(date +%s.%N); "$@" > /dev/null 2>&1; local rc=$?; echo "$(echo "$(date +%s.%N) - $s" | bc) s rc=$rc : $*"; }
t python -m pfjax train --config tiny_f1 --dataroot world --workdir r1 --steps 20 --no-progress
t python -m pfjax train --config tiny_f1 --dataroot world --workdir r2 --steps 20 --no-progress
t python -m pfjax track --config tiny --init random --dataroot world --split val --out a.json --no-progress
t python -m pfjax track --config tiny --init random --dataroot world --split val --out b.json --no-progress
t python -m pfjax demo --out d1 --no-progress
t python -m pfjax demo --out d2 --no-progress
du -sh $PFJAX_COMPILE_CACHE
