"""Loader throughput, cold (decode + resize + cache write) and cached, in keyframes per second.

    pfjax world --out worlds/bw --scenes 1 --val-scenes 1        # 2 scenes x 40 keyframes, 640x360
    python -m pfjax.data.bench --dataroot worlds/bw --version v1.0-trainval --final 800x320 640x256

Each config gets a fresh cache folder; 'cached' is the best of ``--repeats`` reloads and reads
every image page (``mmap=True`` returns memory maps, so touching them is part of the cost).
Prints one JSON line per (config, mmap); *_cpu_s is process CPU time (all threads), less
sensitive than wall time to other load on the machine.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time

import numpy as np

from pfjax.data.loader import LoaderConfig, load_scenes


def _timed(dataroot, version, split, cfg):
    t, c = time.perf_counter(), time.process_time()
    scenes = load_scenes(dataroot, version, split, cfg, progress=False)
    checksum = sum(int(np.asarray(s.images[:, :, ::16, ::16]).sum()) for s in scenes)
    for s in scenes:
        np.asarray(s.images).max()  # touch every page
    return time.perf_counter() - t, sum(s.num_frames for s in scenes), checksum, time.process_time() - c


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="all")
    p.add_argument("--final", nargs="+", default=["800x320"], help="final W x H sizes to measure")
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    for final in args.final:
        w, h = map(int, final.lower().split("x"))
        for mmap in (True, False):
            cache = tempfile.mkdtemp(prefix="pfjax-bench-cache-")
            try:
                cfg = LoaderConfig(final_size=(w, h), cache_dir=cache, mmap=mmap)
                cold, frames, c0, cold_cpu = _timed(args.dataroot, args.version, args.split, cfg)
                warm = [_timed(args.dataroot, args.version, args.split, cfg) for _ in range(args.repeats)]
                assert all(r[2] == c0 for r in warm)
                best, _, _, best_cpu = min(warm)
                print(json.dumps(dict(final=[w, h], mmap=mmap, frames=frames, cold_s=round(cold, 2),
                                      cold_fps=round(frames / cold, 1), cold_cpu_s=round(cold_cpu, 2),
                                      cached_s=round(best, 2), cached_fps=round(frames / best, 1),
                                      cached_cpu_s=round(best_cpu, 2))), flush=True)
            finally:
                shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
