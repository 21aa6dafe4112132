"""Run the PF-Track tracker over every scene of a split and write a nuScenes tracking submission.

    pfjax track --dataroot D --version v1.0-trainval --split val --out results.json
    pfjax track --checkpoint WORKDIR --config cpu_default --dataroot D --version V --split val --out r.json
    pfjax track --config tiny --init random --dataroot D --version V --split val --out r.json

Without --checkpoint it uses the shipped model (pfjax/assets/model/: an orbax params item or
checkpoint directory, and config.json naming its config); when none is shipped it says so
and exits 2. Each scene starts from an empty tracker state (ids restart per scene; the
devkit evaluates scene by scene). The result holds exactly the split's sample tokens, boxes
in global coordinates (pfjax.eval.export.tracking_submission).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

SHIPPED = Path(__file__).resolve().parent.parent / "assets" / "model"


def add_arguments(p):
    p.add_argument("--dataroot", required=True, help="nuScenes-format data root")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--out", required=True, help="results JSON to write")
    p.add_argument("--checkpoint", default=None, help="training workdir / checkpoint directory")
    p.add_argument("--config", default=None, help="config name (default: the checkpoint's, else cpu_default)")
    p.add_argument("--init", choices=["random"], default=None, help="random parameters (no checkpoint)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mode", choices=["scan", "loop"], default="scan", help="jitted lax.scan or per-frame loop")
    p.add_argument("--no-progress", action="store_true")


def _checkpoint_config_name(path: Path):
    """The config name recorded next to a checkpoint, if any (config.json or meta)."""
    for cand in [path / "config.json", path.parent / "config.json"]:
        if cand.is_file():
            try:
                d = json.loads(cand.read_text())
                return d.get("name") or d.get("config")
            except (OSError, json.JSONDecodeError):
                pass
    for meta in sorted(path.glob("**/meta/*")):
        try:
            d = json.loads(meta.read_text())
            if isinstance(d, dict) and (d.get("config") or d.get("config_name")):
                return d.get("config") or d.get("config_name")
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
    return None


def resolve_model(args):
    """-> (cfg, params, description), or None (message printed) when there is no model."""
    import jax

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.errors import DatasetError

    if args.checkpoint is None and args.init is None:
        if not (SHIPPED.is_dir() and any(p.name != ".gitkeep" for p in SHIPPED.iterdir())):
            print(f"pfjax track: no shipped model (nothing in {SHIPPED}); "
                  "pass --checkpoint WORKDIR, or --config NAME --init random", file=sys.stderr)
            return None
        args.checkpoint = str(SHIPPED)
    if args.checkpoint is not None:
        path = Path(args.checkpoint)
        if not path.exists():
            raise DatasetError("checkpoint not found", file=str(path))
        name = args.config or _checkpoint_config_name(path) or "cpu_default"
        cfg = get_config(name)
        from pfjax.train.checkpoint import load_params
        abstract = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
        return cfg, load_params(path, abstract), f"checkpoint {path} (config {cfg.name})"
    cfg = get_config(args.config or "cpu_default")
    return cfg, models.init(jax.random.PRNGKey(args.seed), cfg), f"random init (config {cfg.name}, seed {args.seed})"


def run_scene(params, cfg, frames, mode="scan", bucket=8):
    """One scene -> (outputs dict of NumPy [T, K_out, ...], overflow flag). T is padded up to a multiple of
    ``bucket`` (repeating the last frame; causal, so earlier outputs are unchanged) so
    scenes of nearby lengths share one compiled scan."""
    import jax
    import numpy as np

    from pfjax import tracker

    T = int(frames["images"].shape[0])
    if mode == "loop":
        state, out = tracker.track_loop(params, cfg, frames)
        return out, bool(state.overflow)
    Tp = -(-T // bucket) * bucket
    if Tp != T:
        frames = {k: np.concatenate([v, np.repeat(v[-1:], Tp - T, 0)], 0) for k, v in frames.items()}
    state, out = tracker.track_sequence(params, cfg, frames)
    return {k: np.asarray(v)[:T] for k, v in jax.device_get(out).items()}, bool(state.overflow)


def run(args) -> int:
    import jax  # noqa: F401  (heavy imports here, not at module import)

    from pfjax.classes import CAMERAS
    from pfjax.data import LoaderConfig, load_scenes

    model = resolve_model(args)
    if model is None:
        return 2
    cfg, params, what = model
    print(f"pfjax track: {what}", file=sys.stderr)
    loader_cfg = LoaderConfig(final_size=tuple(cfg.model.image_size), cameras=CAMERAS[: cfg.model.num_cameras])
    scenes = load_scenes(args.dataroot, args.version, args.split, loader_cfg, progress=not args.no_progress)
    from tqdm import tqdm

    outputs, overflow, t0 = [], 0, time.time()
    frames_total = 0
    for scene in tqdm(scenes, desc=f"track {args.split}", unit="scene", disable=args.no_progress):
        out, over = run_scene(params, cfg, scene.frames(), args.mode)
        outputs.append(out)
        overflow += int(over)
        frames_total += scene.num_frames
    from pfjax.eval.export import tracking_submission

    sub = tracking_submission(scenes, outputs)
    out_path = Path(args.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(sub))
    dt = time.time() - t0
    if overflow:
        print(f"pfjax track: warning: {overflow} scene(s) had more births than free track slots "
              f"(num_slots={cfg.tracker.num_slots}); the lowest-scoring were dropped", file=sys.stderr)
    n_boxes = sum(len(v) for v in sub["results"].values())
    print(f"pfjax track: {len(scenes)} scenes, {frames_total} frames, {n_boxes} boxes in {dt:.1f} s "
          f"({frames_total / max(dt, 1e-9):.1f} frames/s incl. compile) -> {out_path}", file=sys.stderr)
    return 0
