"""A training checkpoint given by a relative path loads as one given absolutely (orbax alone reads a
relative directory as an empty checkpoint: `pfjax track --checkpoint runs/f1` and `--init runs/f1`
then failed with "parameter ... missing")."""
import numpy as np
import orbax.checkpoint as ocp


def test_relative_checkpoint_path_reads_the_same_params(tmp_path, monkeypatch):
    from pfjax.models.load import _stored_params

    params = {"head": {"kernel": np.arange(6, dtype=np.float32).reshape(2, 3), "bias": np.ones(3, np.float32)}}
    ckpt = ocp.StandardCheckpointer()
    ckpt.save((tmp_path / "run" / "checkpoints" / "7" / "params").absolute(), params)
    ckpt.wait_until_finished()
    shapes_abs, read_abs, _ = _stored_params(tmp_path / "run")
    monkeypatch.chdir(tmp_path)
    for rel in ("run", "run/checkpoints", "run/checkpoints/7"):
        shapes, read, pdir = _stored_params(rel)
        assert shapes == shapes_abs == {"['head']['bias']": (3,), "['head']['kernel']": (2, 3)}, rel
        got = read()
        np.testing.assert_array_equal(got["head"]["kernel"], params["head"]["kernel"])
        assert pdir.is_absolute()
