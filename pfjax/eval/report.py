"""Readable tables of a metrics summary and per-class curve PNGs (matplotlib, Agg backend)."""
from __future__ import annotations

import math
from pathlib import Path

TRACKING_FORMAT = {"amota": "%.3f", "amotp": "%.3f", "recall": "%.3f", "motar": "%.3f", "mota": "%.3f",
                   "motp": "%.3f", "tid": "%.2f", "lgd": "%.2f", "faf": "%.1f"}


def _fmt(metric, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "nan"
    return TRACKING_FORMAT.get(metric, "%d") % v


def tracking_table(summary: dict, footer: bool = True) -> str:
    """Per-class rows and the overall row, the devkit's ``print_final_metrics`` layout, but the
    overall GT is the total count over the classes (the summary's ``gt``, as the devkit's, is the
    per-class mean) and says so under the table. ``footer``: a last line with AMOTA, AMOTP, IDS
    and the evaluation time."""
    metrics = list(summary["label_metrics"])
    classes = list(next(iter(summary["label_metrics"].values())))
    rows = [["class"] + [m.upper() for m in metrics]]
    for c in classes:
        rows.append([c] + [_fmt(m, summary["label_metrics"][m][c]) for m in metrics])
    overall = {m: summary[m] for m in metrics}
    gt_total = None
    if "gt" in metrics:
        counts = [v for v in summary["label_metrics"]["gt"].values() if v is not None and not math.isnan(v)]
        gt_total = overall["gt"] = float(sum(counts))
    rows.append(["overall"] + [_fmt(m, overall[m]) + ("*" if m == "gt" else "") for m in metrics])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(x.rjust(w) if i else x.ljust(w) for i, (x, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    lines.insert(len(lines) - 1, "-" * len(lines[0]))
    if gt_total is not None:
        mean = summary.get("gt")
        mean = "nan" if mean is None or math.isnan(mean) else f"{mean:.1f}"
        lines.append(f"* GT overall: {gt_total:.0f} boxes in all (metrics_summary.json's gt is the devkit's "
                     f"per-class mean, {mean})")
    if footer:
        lines.append(f"AMOTA {summary['amota']:.4f}  AMOTP {summary['amotp']:.4f}  IDS {summary['ids']:.0f}  "
                     f"eval {summary['eval_time']:.2f} s")
    return "\n".join(lines)


def detection_table(summary: dict) -> str:
    """mAP, TP errors, NDS and per-class AP / errors, the devkit's printout."""
    names = {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE", "attr_err": "mAAE"}
    lines = [f"mAP: {summary['mean_ap']:.4f}"]
    lines += [f"{names[k]}: {v:.4f}" for k, v in summary["tp_errors"].items()]
    lines += [f"NDS: {summary['nd_score']:.4f}", f"Eval time: {summary['eval_time']:.2f}s", "",
              "%-20s  %-6s  %-6s  %-6s  %-6s  %-6s  %-6s" % ("class", "AP", "ATE", "ASE", "AOE", "AVE", "AAE")]
    for c, ap in summary["mean_dist_aps"].items():
        tp = summary["label_tp_errors"][c]
        lines.append("%-20s  %-6.3f  %-6.3f  %-6.3f  %-6.3f  %-6.3f  %-6.3f" % (
            c, ap, tp["trans_err"], tp["scale_err"], tp["orient_err"], tp["vel_err"], tp["attr_err"]))
    return "\n".join(lines)


def tracking_curves(summary: dict, out_dir) -> list:
    """One PNG per class with GT: MOTAR, MOTA and measured recall against the hypothetical recall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for c, md in summary["_metric_data"].items():
        if all(math.isnan(x) for x in md["recall_hypo"]):
            continue
        fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
        for key, style in (("motar", "-o"), ("mota", "-s"), ("recall", "--")):
            ax.plot(md["recall_hypo"], md[key], style, ms=3, label=key.upper())
        ax.set_xlabel("recall threshold (hypothetical)")
        ax.set_xlim(0, 1.02)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title(f"{c}: AMOTA {summary['label_metrics']['amota'][c]:.3f}")
        ax.legend(loc="lower left", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"{c}_recall_mota.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths
