"""Ship a trained model: the latest orbax checkpoint's params -> the shipped format.

    python experiments/ship_model.py --checkpoint runs/f3_q500 --config f3 --out pfjax/assets/model \\
        --note "f3 500 steps on train_s1, init f1 1800 steps"

Reads the params of the newest step under WORKDIR/checkpoints (or of the step directory given)
with ``pfjax.models.load.load_params`` (shapes checked against --config's model), and
writes ``OUT/params.msgpack`` (flax msgpack, float32) and ``OUT/config.json`` (the config name
plus provenance: the training command of this run and of its --init run, steps, world, final
training metrics, param count, file size, date, note; with ``--legs``, the rows of each legs table, e.g.
every leg and its minutes of a chain of runs). Prints the size in MB. Afterwards
``pfjax track`` / ``pfjax demo`` use OUT (the package's assets/model, or $PFJAX_MODEL_DIR=OUT).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _shown(path: Path) -> str:
    """``path`` as the model records it: relative to the current folder when inside it (no machine's
    absolute path goes into a shipped model), else as given."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _metrics_at(workdir: Path, step):
    """The last metrics.jsonl record at or before ``step`` (a run still training has logged past it)."""
    try:
        recs = [json.loads(ln) for ln in (workdir / "metrics.jsonl").read_text().splitlines() if ln.strip()]
    except (OSError, json.JSONDecodeError):
        return None
    recs = [r for r in recs if step is None or r.get("step", 0) <= step]
    return recs[-1] if recs else None


def _workdir_of(path: Path) -> Path | None:
    for cand in (path, path.parent, path.parent.parent):
        if (cand / "config.json").is_file() and (cand / "checkpoints").is_dir():
            return cand
    return None


def provenance(path: Path, depth: int = 0) -> dict:
    """What is known about the training run behind ``path`` (a workdir / checkpoint, or a shipped-model
    folder: then the training it recorded, with its checksum to tell which model it was)."""
    from pfjax.models.export import is_model_dir, read_model_info
    from pfjax.models.load import params_dir

    if is_model_dir(path):
        info = read_model_info(path)
        return dict(info.get("training") or {}, shipped_as=str(path), params_sha256=info.get("params_sha256"))
    out = {}
    try:
        out["step"] = int(params_dir(path).parent.name)
    except Exception:  # noqa: BLE001 - not an orbax run (then only what follows)
        pass
    wd = _workdir_of(path)
    rec = _read_json(wd / "config.json") if wd else None
    if not isinstance(rec, dict):
        return out
    out["workdir"] = _shown(wd)
    cmd = ["pfjax", "train", "--config", str(rec.get("config_name")), "--dataroot", str(rec.get("dataroot")),
           "--version", str(rec.get("version")), "--workdir", str(wd), "--steps", str(rec.get("steps"))]
    if rec.get("init"):
        cmd += ["--init", str(rec["init"])]
    out.update(config_name=rec.get("config_name"), command=shlex.join(cmd), total_steps=rec.get("steps"))
    world = _read_json(Path(str(rec.get("dataroot"))) / "pfjax_world.json")
    if isinstance(world, dict):
        out["world"] = dict(dataroot=rec.get("dataroot"), seed=world.get("seed"), samples=world.get("samples"),
                            resolution=world.get("resolution"), difficulty=world.get("difficulty"),
                            scenes=len(world.get("scenes") or {}))
    else:
        out["world"] = dict(dataroot=rec.get("dataroot"))
    last = _metrics_at(wd, out.get("step"))
    if last:
        out["final_metrics"] = {k: last[k] for k in ("step", "loss", "centre_err", "layers_cls", "refined_cls", "motion")
                                if k in last}
    if rec.get("init") and depth < 3:
        out["init_run"] = provenance(Path(rec["init"]), depth + 1)
    return out


def read_legs(paths) -> list:
    """``--legs`` JSON-lines tables -> [{"file": path, "legs": [row, ...]}] (a bad file: DatasetError naming it)."""
    from pfjax.errors import DatasetError

    out = []
    for path in paths:
        try:
            rows = [json.loads(ln) for ln in Path(path).read_text().splitlines() if ln.strip()]
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"cannot read the legs table ({e})", file=str(path)) from None
        out.append(dict(file=_shown(path), legs=rows))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__)
    p.add_argument("--checkpoint", required=True, type=Path, help="training workdir, its checkpoints/ or a step directory")
    p.add_argument("--config", required=True, help="config name the params belong to (e.g. f3); recorded in config.json")
    p.add_argument("--out", required=True, type=Path, help="output folder (e.g. pfjax/assets/model)")
    p.add_argument("--note", default="", help="free text recorded in config.json")
    p.add_argument("--legs", nargs="*", type=Path, default=[], metavar="LEGS.jsonl",
                   help="JSON-lines tables of the training legs (one object per leg, e.g. its minutes) recorded in config.json")
    args = p.parse_args(argv)

    import jax

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.errors import DatasetError
    from pfjax.models.export import PARAMS_FILE, load_model_dir, save_model
    from pfjax.models.load import load_params

    try:
        cfg = get_config(args.config)
        abstract = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
        params = load_params(args.checkpoint, abstract)
        legs = dict(legs=read_legs(args.legs)) if args.legs else {}
        info = dict(source_checkpoint=_shown(args.checkpoint), training=provenance(args.checkpoint),
                    note=args.note, **legs, shipped_with=shlex.join(["python", "experiments/ship_model.py"] + list(
                        sys.argv[1:] if argv is None else argv)))
        meta = save_model(params, args.config, args.out, info)
        back = load_model_dir(args.out, abstract)  # read it back: the shipped file must load
    except DatasetError as e:
        print(f"ship_model: error: {e}", file=sys.stderr)
        return 2
    same = all(bool((a == b).all()) for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(back), strict=True))
    mb = (args.out / PARAMS_FILE).stat().st_size / 1e6
    print(f"shipped {args.config} (step {meta['training'].get('step')}, {meta['param_count']:,} params) -> "
          f"{args.out / PARAMS_FILE}: {mb:.2f} MB; reads back {'exactly' if same else 'WITH DIFFERENCES'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
