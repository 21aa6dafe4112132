"""Bad input: each case raises one DatasetError naming file, token, field and value; the CLI
prints one line and exits 2; nothing half-written is left in the image cache."""
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from nuscenes_fixture import make_dataset
from pfjax.cli import main as cli_main
from pfjax.data import LoaderConfig, load_scenes
from pfjax.errors import DatasetError

VERSION = "v1.0-custom"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad") / "base"
    make_dataset(root, VERSION, scene_names=("scene-0061",), n_samples=3, image_wh=(64, 36))
    return root


@pytest.fixture
def ds(base, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(base, root)
    return root


def table(root, name):
    return json.loads((root / VERSION / f"{name}.json").read_text())


def write(root, name, recs):
    (root / VERSION / f"{name}.json").write_text(json.dumps(recs))


def cam_keyframes(root, channel="CAM_FRONT"):
    sensor = [s["token"] for s in table(root, "sensor") if s["channel"] == channel][0]
    cs = {c["token"] for c in table(root, "calibrated_sensor") if c["sensor_token"] == sensor}
    return [sd for sd in table(root, "sample_data") if sd["is_key_frame"] and sd["calibrated_sensor_token"] in cs]


def load(root, cache=None, split="all"):
    cfg = LoaderConfig(final_size=(32, 12), gt_capacity=8, future_len=2, cache=cache is not None,
                       cache_dir=str(cache) if cache else None)
    return load_scenes(root, VERSION, split, cfg, progress=False)


def expect(root, file, token, field, value, split="all", capsys=None):
    """load_scenes raises one DatasetError naming all four; `pfjax data check` exits 2 with it."""
    with pytest.raises(DatasetError) as e:
        load(root, split=split)
    msg = str(e.value)
    for part in (file, token, field):
        if part is not None:
            assert str(part) in msg, (part, msg)
    if value is not None:
        assert repr(value)[:60] in msg or str(value) in msg, (value, msg)
    assert str(file) in str(e.value.file) and str(field) in str(e.value.field)
    assert token is None or e.value.token == token
    if capsys is not None:
        capsys.readouterr()
        argv = ["data", "check", "--dataroot", str(root), "--version", VERSION, "--no-progress"]
        rc = cli_main(argv + (["--split", split] if split != "all" else []))
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert str(field) in err and err.startswith("pfjax data: error:")
    return msg


def test_missing_table(ds, capsys):
    (ds / VERSION / "sample_annotation.json").unlink()
    expect(ds, f"{VERSION}/sample_annotation.json", None, "table", "sample_annotation", capsys=capsys)


@pytest.mark.parametrize("how", ["truncated", "invalid"])
def test_bad_json(ds, capsys, how):
    p = ds / VERSION / "sample.json"
    text = p.read_text()
    p.write_text(text[: len(text) // 2] if how == "truncated" else text.replace("[", "{", 1))
    msg = expect(ds, f"{VERSION}/sample.json", None, "line ", None, capsys=capsys)
    assert "JSON" in msg


@pytest.mark.parametrize("how", ["missing", "garbage", "truncated"])
def test_bad_image(ds, capsys, how):
    sd = cam_keyframes(ds)[1]
    p = ds / sd["filename"]
    if how == "missing":
        p.unlink()
    elif how == "garbage":
        p.write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg" * 20)
    else:
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    expect(ds, sd["filename"] if how != "missing" else f"{VERSION}/sample_data.json", sd["token"], "filename",
           sd["filename"], capsys=capsys)


def test_missing_camera(ds, capsys):
    gone = cam_keyframes(ds, "CAM_BACK")[2]
    recs = [r for r in table(ds, "sample_data") if r["token"] != gone["token"]]
    for r in recs:  # keep the sample_data chain intact around the removed record
        if r["next"] == gone["token"]:
            r["next"] = gone["next"]
        if r["prev"] == gone["token"]:
            r["prev"] = gone["prev"]
    write(ds, "sample_data", recs)
    expect(ds, f"{VERSION}/sample_data.json", gone["sample_token"], "channel", "CAM_BACK", capsys=capsys)


@pytest.mark.parametrize("which", ["sample_next", "sample_prev", "annotation_next"])
def test_broken_chain(ds, capsys, which):
    name = "sample" if which.startswith("sample") else "sample_annotation"
    recs = table(ds, name)
    rec = [r for r in recs if r["next"]][0]
    if which == "sample_prev":
        rec = [r for r in recs if r["prev"]][0]
        rec["prev"], field, value = "deadbeef", "prev", "deadbeef"
    else:
        rec["next"], field, value = "0123abcd", "next", "0123abcd"
    write(ds, name, recs)
    msg = expect(ds, f"{VERSION}/{name}.json", rec["token"], field, value, capsys=capsys)
    assert "chain" in msg


@pytest.mark.parametrize("name,field,bad", [
    ("ego_pose", "translation", [1.0, float("nan"), 0.0]),
    ("ego_pose", "rotation", [float("inf"), 0.0, 0.0, 0.0]),
    ("calibrated_sensor", "translation", [float("nan"), 0.0, 1.0]),
    ("sample_annotation", "translation", [float("nan"), 1.0, 1.0]),
    ("sample_annotation", "size", [1.0, float("inf"), 1.0]),
    ("sample_annotation", "rotation", [0.0, 0.0, 0.0, 0.0]),
    ("ego_pose", "rotation", [1.01, 0.0, 0.0, 0.0]),
    ("calibrated_sensor", "rotation", [0.0, 0.0, 0.0, 0.0]),
])
def test_bad_numbers(ds, capsys, name, field, bad):
    recs = table(ds, name)
    if name == "sample_annotation":  # one of a detection class (non-detection ones are dropped unread)
        rec = recs[0]
    elif name == "ego_pose":
        rec = [r for r in recs if r["token"] == cam_keyframes(ds)[1]["ego_pose_token"]][0]
    else:
        rec = [r for r in recs if r["token"] == cam_keyframes(ds)[0]["calibrated_sensor_token"]][0]
    rec[field] = bad
    write(ds, name, recs)
    msg = expect(ds, f"{VERSION}/{name}.json", rec["token"], field, None, capsys=capsys)
    assert ("nan" in msg.lower() or "inf" in msg.lower()) if any(map(math.isinf, bad)) or any(map(math.isnan, bad)) \
        else "quaternion" in msg
    assert repr(bad) in msg


@pytest.mark.parametrize("bad", ["../outside/CAM_FRONT.jpg", "/etc/passwd", "samples/../../x.jpg"])
def test_filename_escapes_dataroot(ds, capsys, bad):
    recs = table(ds, "sample_data")
    tok = cam_keyframes(ds)[0]["token"]
    for r in recs:
        if r["token"] == tok:
            r["filename"] = bad
    write(ds, "sample_data", recs)
    msg = expect(ds, f"{VERSION}/sample_data.json", tok, "filename", bad, capsys=capsys)
    assert "escapes DATAROOT" in msg


@pytest.mark.parametrize("name, field, bad", [
    ("scene", "token", "../../../../escaped"), ("sample", "token", "a/b"), ("sample_data", "token", "a\\b"),
    ("scene", "name", "scene-0061/.."), ("scene", "token", ".."),
])
def test_token_unsafe_in_a_file_name(ds, capsys, tmp_path, name, field, bad):
    """A token or scene name becomes part of file names (the image cache's, the videos'): one with a
    separator or '..' is refused by the loader and by `pfjax data check` (exit 2), and nothing is written."""
    recs = table(ds, name)
    i = len(recs) - 1
    token = recs[i]["token"] if field == "name" else f"#{i}"
    recs[i][field] = bad
    write(ds, name, recs)
    msg = expect(ds, f"{VERSION}/{name}.json", token, field, bad, capsys=capsys)
    assert "unsafe in a file name" in msg
    with pytest.raises(DatasetError):
        load(ds, cache=tmp_path / "cache")
    assert not (tmp_path / "cache").exists() and not list(tmp_path.parent.glob("escaped*"))
    from pfjax.eval.gt import Tables as EvalTables
    with pytest.raises(DatasetError, match="unsafe in a file name"):   # (pfjax eval's own reader of the tables)
        EvalTables(ds, VERSION)


def test_image_cache_names_stay_in_its_folder(tmp_path):
    from pfjax.data.cache import ImageCache

    cache = ImageCache(tmp_path / "cache")
    assert cache.path("3e8750f331d7499e9b5123e9eb70f2e2", "c", "s").parent == tmp_path / "cache"
    with pytest.raises(DatasetError, match="unsafe in a file name"):
        cache.path("../../x", "c", "s")


@pytest.mark.parametrize("split", ["test", "nonsense"])
def test_split_without_scenes(ds, capsys, split):
    msg = expect(ds, "splits.json" if split == "nonsense" else "nuscenes_splits.json", None, "split", split,
                 split=split, capsys=capsys)
    assert "split" in msg


def test_cli_subprocess_no_traceback(ds):
    (ds / VERSION / "ego_pose.json").write_text("[{")
    proc = subprocess.run([sys.executable, "-m", "pfjax", "data", "check", "--dataroot", str(ds), "--version", VERSION],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "ego_pose.json" in proc.stderr


def test_nothing_half_written_in_cache(ds, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    p = ds / cam_keyframes(ds)[2]["filename"]
    good = p.read_bytes()
    p.write_bytes(good[:100])
    with pytest.raises(DatasetError):
        load(ds, cache)
    assert not cache.exists() or not any(cache.iterdir())
    p.write_bytes(good)

    import pfjax.data.images as images
    real, calls = images.decode_resized, []

    def interrupted(*a, **kw):  # Ctrl-C after a few images were written into the cache file
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(images, "decode_resized", interrupted)
    with pytest.raises(KeyboardInterrupt):
        load(ds, cache)
    assert len(calls) >= 5 and (not cache.exists() or not any(cache.iterdir()))
    monkeypatch.undo()

    def interrupted_save(f, arr, **kw):  # Ctrl-C while the cache file is being written
        f.write(b"\x93NUMPY partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "save", interrupted_save)
    with pytest.raises(KeyboardInterrupt):
        load(ds, cache)
    assert not any(cache.iterdir())
    monkeypatch.undo()
    load(ds, cache)
    assert [f.suffix for f in cache.iterdir()] == [".npy"]
