"""`pfjax track` end to end on the tiny world (tiny config, random weights, per-frame loop)."""
import json

import pytest

from pfjax import cli
from pfjax.tracker import cli as track_cli


def test_track_without_checkpoint_or_shipped_model_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(track_cli, "SHIPPED", tmp_path / "no_model")
    rc = cli.main(["track", "--dataroot", str(tmp_path), "--split", "val", "--out", str(tmp_path / "r.json")])
    assert rc == 2 and "no shipped model" in capsys.readouterr().err


def test_track_writes_submission_with_exactly_the_split_samples(tiny_world, tmp_path):
    from pfjax.data import load_scenes, LoaderConfig
    from pfjax.classes import CAMERAS

    root, version = tiny_world
    out = tmp_path / "results.json"
    rc = cli.main(["track", "--config", "tiny", "--init", "random", "--dataroot", str(root), "--version", version,
                   "--split", "val", "--out", str(out), "--mode", "loop", "--no-progress"])
    assert rc == 0
    sub = json.loads(out.read_text())
    scenes = load_scenes(root, version, "val", LoaderConfig(final_size=(64, 32), cameras=CAMERAS[:2]), progress=False)
    tokens = {t for s in scenes for t in s.sample_tokens}
    assert set(sub["results"]) == tokens and sub["meta"]["use_camera"] is True
    for boxes in sub["results"].values():
        ids = [b["tracking_id"] for b in boxes]
        assert len(ids) == len(set(ids))
