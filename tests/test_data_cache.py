"""The decoded-image cache: the second load reads it (faster, identical); a changed source
image or preprocessing config invalidates it; cache=False writes nothing."""
import os

import numpy as np
import pytest
from PIL import Image

import pfjax.data.loader as loader_mod
from nuscenes_fixture import make_dataset
from pfjax.data import LoaderConfig, load_scenes

VERSION = "v1.0-custom"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    truth = make_dataset(root / "data", VERSION, n_samples=4, image_wh=(640, 360))
    return root / "data", root / "cache", truth


def cfg(cache_dir, **kw):
    return LoaderConfig(**{"final_size": (320, 128), "gt_capacity": 8, "future_len": 2, "cache_dir": str(cache_dir), **kw})


@pytest.fixture
def decodes(monkeypatch):
    calls = []
    real = loader_mod.decode_all

    def counting(jobs, *a, **kw):
        calls.append(len(jobs))
        return real(jobs, *a, **kw)

    monkeypatch.setattr(loader_mod, "decode_all", counting)
    return calls


def same(a, b):
    for x, y in zip(a, b):
        assert np.array_equal(x.images, y.images) and np.array_equal(x.lidar2img, y.lidar2img)
        assert np.array_equal(x.gt_boxes, y.gt_boxes) and x.sample_tokens == y.sample_tokens


def test_second_load_reads_cache(ds, decodes):
    root, cache, _ = ds
    first = load_scenes(root, VERSION, "all", cfg(cache), progress=False)
    second = load_scenes(root, VERSION, "all", cfg(cache), progress=False)
    # 2 scenes x 4 keyframes x 6 cameras decoded by the first load, none by the second (its
    # speed-up is measured by `python -m pfjax.data.bench`, not timed in a test)
    assert decodes == [24, 24]
    same(first, second)
    assert isinstance(second[0].images, np.memmap) and not second[0].images.flags.writeable
    in_memory = load_scenes(root, VERSION, "all", cfg(cache, mmap=False), progress=False)
    assert not isinstance(in_memory[0].images, np.memmap)
    same(first, in_memory)
    assert len(decodes) == 2
    assert sorted(p.suffix for p in cache.iterdir()) == [".npy", ".npy"]


def test_changed_image_or_config_invalidates(ds, decodes):
    root, cache, truth = ds
    before = load_scenes(root, VERSION, "all", cfg(cache), progress=False)
    n0 = len(decodes)
    fname = truth["scenes"][0]["frames"][1]["cams"]["CAM_FRONT"]["filename"]
    Image.new("RGB", (640, 360), (255, 0, 0)).save(root / fname, quality=95)
    after = load_scenes(root, VERSION, "all", cfg(cache), progress=False)
    assert decodes[n0:] == [24]  # only the scene whose image changed
    red = after[0].images[1, 0].reshape(-1, 3).mean(0)
    assert red[0] > 240 and red[1] < 15 and not np.array_equal(before[0].images, after[0].images)
    same(before[1:], after[1:])
    assert len(list(cache.glob(f"{truth['scenes'][0]['token']}-*.npy"))) == 1  # stale entry removed
    st = os.stat(root / fname)  # touching the file (same bytes, new mtime) also invalidates
    os.utime(root / fname, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    load_scenes(root, VERSION, "all", cfg(cache), progress=False)
    assert decodes[n0 + 1:] == [24]
    other = load_scenes(root, VERSION, "all", cfg(cache, final_size=(160, 64)), progress=False)
    assert decodes[n0 + 2:] == [24, 24] and other[0].images.shape[2:4] == (64, 160)
    assert len(list(cache.glob("*.npy"))) == 4  # both configs kept side by side


def test_no_cache_writes_nothing(ds, tmp_path):
    root, _, _ = ds
    scenes = load_scenes(root, VERSION, "mini_val", cfg(tmp_path / "c", cache=False), progress=False)
    assert scenes[0].images.flags.writeable and not (tmp_path / "c").exists()


def test_unwritable_cache_falls_back(ds, tmp_path):
    root, _, _ = ds
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    with pytest.warns(UserWarning, match="image cache not written"):
        scenes = load_scenes(root, VERSION, "mini_val", cfg(blocker / "cache"), progress=False)
    assert scenes[0].images.shape == (4, 6, 128, 320, 3)
