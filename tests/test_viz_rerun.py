"""pfjax viz --rerun: a recording of a tiny tracked scene, read back with Rerun's own reader (cameras with an image
per frame, LiDAR points, GT and track boxes with their counts per frame, track ids as labels, forecast strips,
the frame timeline); and the one-line error when the extra is missing."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _gt_tracking_results(scenes):
    """A tracking submission of the scenes' own GT (ids = instances), each box with its GT future as forecast."""
    from pfjax.demo import attach_forecasts
    from pfjax.eval.export import tracking_submission

    outputs = []
    for sc in scenes:
        valid = sc.gt_mask & (sc.gt_num_lidar_pts > 0)
        outputs.append(dict(boxes=np.nan_to_num(sc.gt_boxes), scores=np.ones(valid.shape, np.float32),
                            labels=sc.gt_labels, ids=np.where(valid, sc.gt_ids, -1), valid=valid,
                            forecast=sc.gt_future))
    return attach_forecasts(tracking_submission(scenes, outputs), scenes, outputs)


def _columns(path):
    """entity path -> list of (frame or None, {component column: value list}) rows, from Rerun's reader."""
    from rerun.chunk import RrdReader

    rows = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        frames = batch.column("frame").to_pylist() if "frame" in names else [None] * batch.num_rows
        data = {n: batch.column(n).to_pylist() for n in names if ":" in n}
        for i, f in enumerate(frames):
            rows.setdefault(str(chunk.entity_path), []).append((f, {n: v[i] for n, v in data.items() if v[i] is not None}))
    return rows


@pytest.mark.slow
def test_recording_of_a_tracked_scene_reads_back(tiny_world, tmp_path):
    pytest.importorskip("rerun")
    from pfjax.data import LoaderConfig, load_scenes
    from pfjax.eval.export import META

    root, version = tiny_world
    scenes = load_scenes(root, version, "val", LoaderConfig(final_size=(200, 80), gt_capacity=256, cache=False),
                         progress=False)[:1]
    sc = scenes[0]
    sub = _gt_tracking_results(scenes)
    results = tmp_path / "results.json"
    results.write_text(json.dumps(dict(sub, meta=META)))
    rrd = tmp_path / "out" / "scene.rrd"
    p = subprocess.run([sys.executable, "-m", "pfjax", "viz", "--dataroot", str(root), "--version", version,
                        "--results", str(results), "--scene", sc.name, "--rerun", str(rrd)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert rrd.is_file() and not list(rrd.parent.glob(".*.part"))
    rows = _columns(rrd)
    T = sc.num_frames
    frames_of = lambda entity, col: sorted(f for f, d in rows.get(entity, []) if any(col in n for n in d))
    for ch in sc.camera_names:   # one entity per camera, an image per frame, and the box outlines in it
        assert frames_of(f"/world/ego/{ch}", "blob") == list(range(1, T + 1)), ch
        assert frames_of(f"/world/ego/{ch}/boxes", "strips") == list(range(1, T + 1)), ch
    lidar = [d for f, d in rows["/world/ego/lidar"] if any("positions" in n for n in d)]
    assert len(lidar) == T and all(len(next(v for n, v in d.items() if "positions" in n)) > 1000 for d in lidar)
    tokens = sc.sample_tokens
    for entity, want in (("/world/ego/tracks", [len(sub["results"][t]) for t in tokens]),
                         ("/world/ego/gt", [int(m.sum()) for m in sc.gt_mask])):
        got = {f: len(next(v for n, v in d.items() if "centers" in n)) for f, d in rows[entity] if any("centers" in n for n in d)}
        assert [got.get(t + 1, 0) for t in range(T)] == want, entity
    labels = [lab for f, d in rows["/world/ego/tracks"] for n, v in d.items() if "labels" in n for lab in v]
    ids = {b["tracking_id"] for t in tokens for b in sub["results"][t]}
    assert ids and {lab.split()[0] for lab in labels} == ids
    strips = [s for f, d in rows["/world/ego/forecasts"] for n, v in d.items() if "strips" in n for s in v]
    assert len(strips) > 10 and all(len(s) >= 2 for s in strips)


def test_a_missing_extra_is_one_line(monkeypatch, capsys):
    from pfjax.cli import main

    monkeypatch.setitem(sys.modules, "rerun", None)    # as if rerun-sdk were not installed
    code = main(["viz", "--dataroot", ".", "--results", "x.json", "--scene", "s", "--rerun", "x.rrd"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and '.[rerun]' in err[0], err
