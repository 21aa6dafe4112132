"""nuScenes-format data: tables, validation, the scene loader and its image cache."""
from pfjax.data.types import SceneData

__all__ = ["SceneData", "LoaderConfig", "load_scenes", "loader_config"]


def __getattr__(name):  # lazy: `pfjax data --help` must not import Pillow/NumPy-heavy code
    if name in ("LoaderConfig", "load_scenes", "loader_config", "split_scene_names"):
        from pfjax.data import loader
        return getattr(loader, name)
    raise AttributeError(name)
