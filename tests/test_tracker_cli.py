"""`pfjax track` end to end on the tiny world (tiny config, random weights, per-frame loop)."""
import json


from pfjax import cli
from pfjax.models import load as model_load


def test_track_without_checkpoint_or_shipped_model_exits_2(tiny_world, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("PFJAX_MODEL_DIR", raising=False)
    monkeypatch.setattr(model_load, "SHIPPED", tmp_path / "no_model")
    rc = cli.main(["track", "--dataroot", str(tiny_world[0]), "--split", "val", "--out", str(tmp_path / "r.json")])
    assert rc == 2 and "no shipped model" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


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


def test_track_task_detection_is_the_f1_detector_and_evaluates(tiny_world, tmp_path, capsys):
    """--task detection == detection_submission(detect_sequence) per scene; pfjax eval reads it as detection."""
    import jax
    from pfjax import tracker
    from pfjax.configs import get_config
    from pfjax.data import load_scenes, loader_config
    from pfjax.eval.export import detection_submission

    root, version = tiny_world
    out = tmp_path / "det.json"
    assert cli.main(["track", "--task", "detection", "--config", "tiny", "--init", "random", "--dataroot", str(root),
                     "--version", version, "--split", "val", "--out", str(out), "--no-progress"]) == 0
    sub = json.loads(out.read_text())
    cfg = get_config("tiny")
    params = model_load.load_model(config="tiny", init="random").params
    scenes = load_scenes(root, version, "val", loader_config(cfg), progress=False)
    want = detection_submission(scenes, [jax.device_get(tracker.detect_sequence(params, cfg, s.frames())) for s in scenes])
    assert json.loads(json.dumps(want)) == sub
    assert all("detection_name" in b for boxes in sub["results"].values() for b in boxes)
    capsys.readouterr()
    assert cli.main(["eval", "--dataroot", str(root), "--version", version, "--split", "val",
                     "--results", str(out)]) == 0
    assert "NDS" in capsys.readouterr().out


def test_track_shipped_model_equals_its_params_random_init(tiny_world, tmp_path, monkeypatch, capsys):
    """The shipped format (found via $PFJAX_MODEL_DIR, no --checkpoint) tracks exactly like the
    same parameters: ship models.init(PRNGKey(0)) and compare with --init random --seed 0."""
    import jax

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.models.export import save_model

    root, version = tiny_world
    save_model(models.init(jax.random.PRNGKey(0), get_config("tiny")), "tiny", tmp_path / "model", {})
    monkeypatch.setenv("PFJAX_MODEL_DIR", str(tmp_path / "model"))
    common = ["--dataroot", str(root), "--version", version, "--split", "val", "--mode", "loop", "--no-progress"]
    assert cli.main(["track", "--out", str(tmp_path / "shipped.json")] + common) == 0
    assert "shipped model" in capsys.readouterr().err
    assert cli.main(["track", "--config", "tiny", "--init", "random", "--seed", "0",
                     "--out", str(tmp_path / "random.json")] + common) == 0
    assert json.loads((tmp_path / "shipped.json").read_text()) == json.loads((tmp_path / "random.json").read_text())
