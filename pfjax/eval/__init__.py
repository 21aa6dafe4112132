"""nuScenes evaluation in NumPy/SciPy, equal to the official devkit (nuscenes-devkit 1.2.0 + motmetrics 1.4.0).

    pfjax eval --dataroot D --version V --split val --results results.json [--out DIR] [--json]

    from pfjax.eval import evaluate_tracking, evaluate_detection, forecasting_metrics
    from pfjax.eval.export import tracking_submission, detection_submission

Modules: gt (tables, splits, GT, filters), validate (results checks), mot (motmetrics' accumulator),
tracking (AMOTA & co.), detection (mAP, NDS), forecasting (ADE/FDE), export (tracker outputs ->
results JSON), report (tables, PNGs), cli, devkit (the official devkit as an oracle).
"""


def __getattr__(name):  # lazy, so `pfjax --help` stays fast
    if name == "evaluate_tracking":
        from pfjax.eval.tracking import evaluate_tracking
        return evaluate_tracking
    if name == "evaluate_detection":
        from pfjax.eval.detection import evaluate_detection
        return evaluate_detection
    if name == "forecasting_metrics":
        from pfjax.eval.forecasting import forecasting_metrics
        return forecasting_metrics
    raise AttributeError(name)


__all__ = ["evaluate_tracking", "evaluate_detection", "forecasting_metrics"]
