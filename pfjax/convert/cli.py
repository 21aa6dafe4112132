"""Convert a released PF-Track PyTorch checkpoint into a pfjax shipped-model folder (docs/CONVERT.md).

    pfjax convert --torch f3_q500_800x320.pth --config paper_s --out models/pftrack_s
    pfjax convert --torch f1_q5_e12.pth --config paper_s --stage f1 --out models/pftrack_s_f1 --report
    pfjax track --checkpoint models/pftrack_s --dataroot D --split val --out results.json
    pfjax train --config paper_s_f3 --init models/pftrack_s_f1 --dataroot D --workdir runs/f3

The checkpoint is an mmcv / mmdet3d file (weights under 'state_dict' or 'model', or a bare state_dict;
.pth needs PyTorch: pip install -e '.[convert]') or an .npz of the same keys. --stage (default: f3 when
the file has the tracker's modules, else f1) picks the released model: f3 = the tracker (PF-Track-S
f3_q500_800x320 / PF-Track-F f3_q500_1600x640), f1 = the single-frame detector it starts from. Strict:
every key used once, every pfjax parameter filled, every shape equal; otherwise one line naming the
first key or shape that does not fit, exit 2. --report prints the mapping table (torch key, shape ->
pfjax parameter) and the parameter counts per block. The folder's config is --config for f3 and
--config with the reasoning modules off for f1 (F1_OVERRIDES).
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

# The released f1 detector (tracking=False, no past / future reasoning) as overrides of a paper config.
F1_OVERRIDES = "query_feat=zeros,query_refinement=False,track_refinement=False,prediction=False"


def add_arguments(p):
    p.add_argument("--torch", required=True, metavar="CKPT", help="released checkpoint (.pth / .pt / .bin / .ckpt, or .npz)")
    p.add_argument("--config", default="paper_s", help="pfjax config of the released model: paper_s (800x320) or "
                   "paper_f (1600x640); 'name:field=value' overrides (default paper_s)")
    p.add_argument("--stage", choices=["f1", "f3"], default=None,
                   help="released stage: f3 tracker or f1 detector (default: read from the checkpoint's keys)")
    p.add_argument("--out", required=True, help="shipped-model folder to write (config.json + params.msgpack)")
    p.add_argument("--report", action="store_true", help="print the mapping table and parameter counts per block")
    p.add_argument("--trust-pickle", action="store_true",
                   help="let torch.load run pickled objects of the checkpoint's metadata (only for files you trust)")


def stage_config_name(name: str, stage: str) -> str:
    """The config name the folder records: ``name`` (f3) or ``name`` + F1_OVERRIDES (f1)."""
    if stage == "f3":
        return name
    return f"{name},{F1_OVERRIDES}" if ":" in name else f"{name}:{F1_OVERRIDES}"


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def print_report(table, block_counts, file=None):
    file = file or sys.stdout   # looked up at call time, so a redirected stdout is honoured
    w = max(len(k) for k, _, _ in table)
    print(f"{'torch key'.ljust(w)}  {'shape':<22}  pfjax parameter", file=file)
    for k, s, target in table:
        print(f"{k.ljust(w)}  {str(list(s)):<22}  {target}", file=file)
    print("", file=file)
    bw = max(len(b) for b in block_counts)
    print(f"{'block'.ljust(bw)}  {'released':>12}  {'pfjax':>12}", file=file)
    tt = tj = 0
    for b, (t, j) in block_counts.items():
        print(f"{b.ljust(bw)}  {t:>12,}  {j:>12,}", file=file)
        tt, tj = tt + t, tj + j
    print(f"{'total'.ljust(bw)}  {tt:>12,}  {tj:>12,}", file=file)


def run(args) -> int:
    from pfjax.configs import get_config
    from pfjax.convert import convert, counts, detect_stage
    from pfjax.convert.checkpoint import read_state_dict
    from pfjax.errors import DatasetError
    from pfjax.models.export import save_model

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise DatasetError("--out exists and is not a folder", file=str(out))
    sd = read_state_dict(args.torch, trust_pickle=args.trust_pickle)
    stage = args.stage or detect_stage(sd)
    name = stage_config_name(args.config, stage)
    try:
        cfg = get_config(name)
    except (KeyError, ValueError) as e:
        raise DatasetError(f"bad --config: {str(e).strip(chr(39))}", field="config", value=args.config) from None
    from pfjax.models.load import abstract_params
    abstract = abstract_params(cfg)
    params, table = convert(sd, cfg, stage, abstract, source=args.torch)
    block_counts = counts(cfg, stage, abstract)
    if args.report:
        print_report(table, block_counts)
    released = sum(t for b, (t, _) in block_counts.items() if not b.startswith("loss"))
    meta = save_model(params, name, out, info=dict(
        converted_from=Path(args.torch).name, source_sha256=_sha256(args.torch), stage=stage,
        released_keys=len(sd), released_param_count=released,
        note="converted from a released PF-Track PyTorch checkpoint by pfjax convert (docs/CONVERT.md)"))
    print(f"pfjax convert: {len(sd)} checkpoint keys -> {meta['param_count']:,} parameters of config {name} "
          f"(stage {stage}); wrote {out}")
    return 0
