"""Pictures of a results file: camera views with projected 3-D boxes, a bird's-eye view, mp4 + png.

    from pfjax.viz import render_scene
    mp4, png = render_scene(scene, results, "out/")      # scene: pfjax.data.SceneData

``results`` is a nuScenes results dict (``{"results": {sample_token: [box]}}``, global frame) or
its inner ``results`` mapping. Tracking boxes (``tracking_id``) are coloured by id, detection
boxes by class. A box may carry an optional ``"forecast"``: a list of global ``[x, y]`` future
centres, drawn as a dotted line in the bird's-eye view. ``pfjax viz`` is the command line.
"""
from __future__ import annotations

__all__ = ["render_scene"]


def __getattr__(name):
    if name == "render_scene":
        from pfjax.viz.render import render_scene
        return render_scene
    raise AttributeError(name)
