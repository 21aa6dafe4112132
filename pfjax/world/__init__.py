"""The synthetic nuScenes-format world (a scene: scenario.py; the files: generate.py): generator, scenes, renderer.

    pfjax.world.generate(out, scenes=4, val_scenes=2, samples=40, seed=0)   # write a dataset
    pfjax.world.render_ids(dataroot, scene_name, frame, "CAM_FRONT")       # image + instance ids
"""
from pfjax.world.generate import DEFAULT_RESOLUTION, VERSION, generate, rebuild_scene, render_ids, scene_names
from pfjax.world.render import render_view
from pfjax.world.scenario import build_scene

__all__ = ["generate", "render_ids", "render_view", "build_scene", "rebuild_scene", "scene_names",
           "DEFAULT_RESOLUTION", "VERSION"]
