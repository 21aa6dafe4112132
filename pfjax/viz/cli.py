"""Draw a results file: the six cameras with projected 3-D boxes and a bird's-eye view.

    pfjax viz --dataroot D --version V --results R.json --scene scene-0001 --out DIR

writes DIR/SCENE.mp4 (per frame: the cameras in the nuScenes 2 x 3 layout, FRONT_LEFT FRONT
FRONT_RIGHT over BACK_LEFT BACK BACK_RIGHT, and a bird's-eye view with the ego at the centre,
GT boxes grey, result boxes, past trajectories and, where boxes carry a "forecast" list of
global [x, y] points, dotted forecasts) and DIR/SCENE.png (a summary: bird's-eye snapshots, a
track timeline, per-class metric bars with --metrics). Tracking results are coloured by
tracking_id (one stable colour per id), detection results by class. Results are in global
coordinates and must cover every sample of the scene; an unknown scene or missing samples stop
with a one-line error and exit 2.

    pfjax viz --dataroot D --results R.json --scene scene-0001 [scene-0002 ...] --rerun OUT.rrd

writes a Rerun recording of the scenes instead (pfjax.viz.rerun: the rig, camera images, LIDAR_TOP points,
GT and result boxes, trails and forecasts, boxes projected into each camera; open it with ``rerun OUT.rrd``;
needs ``pip install -e ".[rerun]"``).
"""
from __future__ import annotations


def add_arguments(parser):
    from pfjax.data.splits import add_dataset_arguments

    add_dataset_arguments(parser, split="all", split_help="look the scene up in this split only (default: all scenes)")
    parser.add_argument("--results", required=True, help="results JSON (tracking or detection, global frame)")
    parser.add_argument("--scene", required=True, nargs="+", help="scene name, e.g. scene-0103 (several with --rerun)")
    parser.add_argument("--out", default=None, help="output folder for SCENE.mp4 and SCENE.png (not with --rerun)")
    parser.add_argument("--rerun", default=None, metavar="OUT.rrd",
                        help='write a Rerun recording of the scene(s) instead of the video (pip install -e ".[rerun]")')
    parser.add_argument("--fps", type=float, default=2.0, help="video frames per second (default 2, the keyframe rate)")
    parser.add_argument("--max-frames", type=int, default=None, help="draw only the first N keyframes")
    parser.add_argument("--tile-width", type=int, default=480, help="width of each camera tile in pixels (default 480)")
    parser.add_argument("--range", type=float, default=55.0, dest="range_m",
                        help="half-width of the bird's-eye view in metres (default 55)")
    parser.add_argument("--min-score", type=float, default=0.0, help="hide boxes scored below this")
    parser.add_argument("--metrics", default=None, help="metrics_summary.json (pfjax eval --out) for the summary's bars")
    parser.add_argument("--gt", action="store_true",
                        help="draw the ground-truth boxes (grey) in the camera views too (always in the bird's-eye view)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_scene_by_name(dataroot, version, name, split="all", tile_width=480, lidar_points=0):
    """The named scene as a SceneData, camera images at ``tile_width`` wide (uncropped), with up to
    ``lidar_points`` LIDAR_TOP points per keyframe; DatasetError if absent."""
    from pfjax.data.loader import LoaderConfig, load_scene, split_scene_names
    from pfjax.data.tables import Tables
    from pfjax.errors import DatasetError

    tables = Tables(dataroot, version)
    names = split_scene_names(tables, split)
    if name not in names:
        shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
        raise DatasetError(f"no scene named {name!r} in split {split!r} ({len(names)} scenes: {shown})",
                           file=tables.file("scene"), field="name", value=name)
    scene = tables.scenes_by_name()[name]
    sd = next((r for r in tables.tables["sample_data"].values()
               if r.get("is_key_frame") and "CAM_" in str(r.get("filename", "")) and r.get("width")), None)
    w, h = (int(sd["width"]), int(sd["height"])) if sd else (1600, 900)
    tw = min(int(tile_width), w)
    s = tw / w
    cfg = LoaderConfig(final_size=(tw, int(h * s)), resize_scale=s, cache=False, lidar_points=lidar_points)
    return load_scene(tables, scene, cfg, None)


def run(args) -> int:
    import json

    from pfjax.errors import DatasetError
    from pfjax.eval.validate import read_results
    from pfjax.interrupt import on_interrupt
    from pfjax.outputs import check_output_dir
    from pfjax.viz.render import render_scene

    if args.rerun:
        return write_rerun(args)
    if args.out is None:
        raise DatasetError("give --out (a folder for the video) or --rerun OUT.rrd", field="out")
    if len(args.scene) > 1:
        raise DatasetError("the video takes one --scene (a Rerun recording takes several)", field="scene",
                           value=args.scene)
    args.scene = args.scene[0]
    check_output_dir(args.out)  # before any work
    if args.max_frames is not None and args.max_frames < 1:
        raise DatasetError("--max-frames must be >= 1", field="max_frames", value=args.max_frames)
    data = read_results(args.results)
    metrics = None
    if args.metrics:
        try:
            metrics = json.loads(open(args.metrics).read())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"cannot read metrics: {e}", file=args.metrics) from None
    from pathlib import Path
    import time
    out = Path(args.out)
    existed, started = out.exists(), time.time() - 1.0
    def remove_partial():   # an interrupted drawing leaves no partial video or picture
        for f in (out / f"{args.scene}.mp4", out / f"{args.scene}.png"):
            if f.exists() and f.stat().st_mtime >= started:
                f.unlink()
        remove_empty()

    def remove_empty():
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    try:
        with on_interrupt(remove_partial):
            scene = load_scene_by_name(args.dataroot, args.version, args.scene, args.split, args.tile_width)
            mp4, png = render_scene(scene, data, args.out, fps=args.fps, max_frames=args.max_frames,
                                    tile_width=args.tile_width, range_m=args.range_m, min_score=args.min_score,
                                    metrics=metrics, progress=not args.no_progress, gt_cameras=args.gt)
    except Exception:   # (an error) leave no empty output folder behind
        remove_empty()
        raise
    print(f"wrote {mp4}")
    print(f"wrote {png}")
    return 0


def write_rerun(args) -> int:
    """``--rerun OUT.rrd``: the scenes and results as one Rerun recording (pfjax.viz.rerun)."""
    from pfjax.eval.validate import read_results
    from pfjax.outputs import check_output_file
    from pfjax.viz.rerun import import_rerun, write_recording

    import_rerun()   # the missing extra stops here, before any work
    check_output_file(args.rerun, option="--rerun")
    data = read_results(args.results)
    scenes = [load_scene_by_name(args.dataroot, args.version, name, args.split, tile_width=10 ** 5, lidar_points=400_000)
              for name in args.scene]
    write_recording(args.rerun, scenes, data, lidar=[sc.lidar_points for sc in scenes], min_score=args.min_score,
                    max_frames=args.max_frames)
    print(f"wrote {args.rerun} ({len(scenes)} scene(s); open it with: rerun {args.rerun})")
    return 0
