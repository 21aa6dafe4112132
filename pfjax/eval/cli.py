"""Evaluate a nuScenes results file: tracking (AMOTA, AMOTP, IDS, ... of tracking_nips_2019) or
detection (mAP, NDS, TP errors of detection_cvpr_2019), equal to the official devkit 1.2.0.

    pfjax eval --dataroot /data/nuscenes --version v1.0-trainval --split val --results results.json
    pfjax eval ... --json                # one JSON object with the devkit's metrics_summary.json keys
    pfjax eval ... --out metrics/        # also metrics_summary.json and per-class curve PNGs

The task is read from the results' fields (tracking_name vs detection_name) unless --task is given.
Bad results (missing/extra sample tokens, unknown class, NaN, a size that is not positive, a
rotation of zero norm, a vector of the wrong length, a score outside [0, 1], a tracking id twice
in one sample, more than 500 boxes in a sample, missing fields) stop with a one-line error and
exit 2, as does an --out that cannot be written (checked first).
"""
from __future__ import annotations


def add_arguments(parser):
    from pfjax.data.splits import add_dataset_arguments

    add_dataset_arguments(parser)
    parser.add_argument("--results", required=True, help="results JSON ({'meta': ..., 'results': {token: [box]}})")
    parser.add_argument("--task", choices=("auto", "tracking", "detection"), default="auto",
                        help="which metrics; auto (default) reads it from the boxes' fields "
                             "(tracking_name: tracking, detection_name: detection)")
    parser.add_argument("--out", default=None, help="folder for metrics_summary.json and curve PNGs")
    parser.add_argument("--json", action="store_true", help="print the metrics summary as one JSON object")


def _jsonable(x):
    """NaN stays NaN (as the devkit's json.dump writes it); numpy scalars become floats."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item"):
        return x.item()
    return x


def run(args) -> int:
    import json
    from pathlib import Path

    from pfjax.eval import report
    from pfjax.eval.validate import detect_task, read_results
    from pfjax.outputs import check_output_dir

    if args.out:
        check_output_dir(args.out)  # before any work
    data = read_results(args.results)
    task = detect_task(data) if args.task == "auto" else args.task
    if task == "tracking":
        from pfjax.eval.tracking import evaluate_tracking as evaluate
    else:
        from pfjax.eval.detection import evaluate_detection as evaluate
    summary = evaluate(args.dataroot, args.version, args.split, data, source=args.results)
    summary["meta"] = data["meta"]
    public = _jsonable({k: v for k, v in summary.items() if not k.startswith("_")})
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics_summary.json").write_text(json.dumps(public, indent=2))
        (out / "metrics_details.json").write_text(json.dumps(_jsonable(summary["_metric_data"]), indent=2))
        if task == "tracking":
            report.tracking_curves(summary, out / "plots")
    if args.json:
        print(json.dumps(public))
    else:
        print(report.tracking_table(summary) if task == "tracking" else report.detection_table(summary))
    return 0
