"""The .png summary of a rendered scene: bird's-eye snapshots, a track timeline, per-class metric bars."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _metric_bars(metrics: dict):
    """(title, {class: value}, overall text, second {class: value} or None) from a tracking or detection metrics
    summary, or None. Tracking: AMOTA per class and, beside it, RECALL (AMOTA is 0 for every class of a weak
    tracker, and a panel of zero-length bars reads as empty)."""
    if not isinstance(metrics, dict):
        return None
    lm = metrics.get("label_metrics")
    if isinstance(lm, dict) and isinstance(lm.get("amota"), dict):
        overall = "  ".join(f"{k.upper()} {metrics[k]:.3f}" for k in ("amota", "amotp", "recall", "mota")
                            if isinstance(metrics.get(k), (int, float)))
        if isinstance(metrics.get("ids"), (int, float)):
            overall += f"  IDS {metrics['ids']:.0f}"
        recall = dict(lm["recall"]) if isinstance(lm.get("recall"), dict) else None
        return "AMOTA (dark) and RECALL (light) per class", dict(lm["amota"]), overall, recall
    if isinstance(metrics.get("mean_dist_aps"), dict):
        overall = "  ".join(f"{lab} {metrics[k]:.3f}" for k, lab in (("mean_ap", "mAP"), ("nd_score", "NDS"))
                            if isinstance(metrics.get(k), (int, float)))
        return "AP per class", dict(metrics["mean_dist_aps"]), overall, None
    return None


def write_summary(path, renderer, num_frames: int, metrics: dict | None = None, title: str | None = None,
                  snapshots: int = 4) -> Path:
    """Write the summary picture of ``renderer`` (a render.SceneRenderer) over its first ``num_frames`` frames."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from pfjax.viz.draw import class_color

    path = Path(path)
    scene, frames = renderer.scene, renderer.frames[:num_frames]
    k = max(1, min(snapshots, num_frames))
    picks = sorted(set(np.linspace(0, num_frames - 1, k).round().astype(int).tolist()))
    bars = _metric_bars(metrics) if metrics else None
    fig = plt.figure(figsize=(4 * len(picks), 7.6 if bars is None else 7.6), dpi=100)
    gs = fig.add_gridspec(2, 2 if bars else 1, height_ratios=[4, 2.4], width_ratios=[3, 2] if bars else None,
                          hspace=0.25, wspace=0.2)
    top = gs[0, :].subgridspec(1, len(picks), wspace=0.04)
    for i, t in enumerate(picks):
        ax = fig.add_subplot(top[0, i])
        ax.imshow(renderer.bev(t, size=480, legend=i == 0))
        ts = float(scene.timestamp[t] - scene.timestamp[0])
        ax.set_title(f"frame {t + 1}/{scene.num_frames}  t={ts:.1f}s", fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(gs[1, 0])
    if renderer.tracking:
        keys = []
        for f in frames:
            keys += [key for key in f.keys if key is not None and key not in keys]
        for row, key in enumerate(keys):
            ts = [t for t, f in enumerate(frames) if key in f.keys]
            col = None
            for f in frames:
                if key in f.keys:
                    col = np.asarray(f.colors[f.keys.index(key)]) / 255
                    break
            ax.scatter([t + 1 for t in ts], [row] * len(ts), s=14, color=col, marker="s")
            ax.plot([min(ts) + 1, max(ts) + 1], [row, row], color=col, lw=1, alpha=0.5)
        ax.set_ylabel("track (first seen order)")
        ax.set_title(f"track timeline: {len(keys)} ids over {num_frames} frames", fontsize=9)
        ax.set_ylim(-1, max(1, len(keys)))
    else:
        names = sorted({n for f in frames for n in f.names})
        for n in names:
            ax.plot(range(1, num_frames + 1), [sum(x == n for x in f.names) for f in frames], label=n,
                    color=np.asarray(class_color(n)) / 255)
        if names:
            ax.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.18), frameon=False)
        ax.set_ylabel("boxes")
        ax.set_title("boxes per frame by class", fontsize=9)
    ax.set_xlabel("frame (numbered from 1, as in the snapshots' titles)")
    ax.set_xlim(0.5, num_frames + 0.5)
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))   # frames are whole numbers
    ax.tick_params(labelsize=7)
    if bars:
        name, values, overall, second = bars
        ax = fig.add_subplot(gs[1, 1])
        cls = list(values)

        def num(v):
            return float(v) if isinstance(v, (int, float)) and not math.isnan(v) else 0.0
        vals = [num(values[c]) for c in cls]
        colors = [np.asarray(class_color(c)) / 255 for c in cls]
        if second is not None:   # the light bar behind: recall
            ax.barh(cls, [num(second.get(c)) for c in cls], color=colors, alpha=0.3, height=0.8)
        ax.barh(cls, vals, color=colors, height=0.45 if second is not None else 0.8)
        for y, (c, v) in enumerate(zip(cls, vals)):
            raw = values[c]
            text = "nan" if not isinstance(raw, (int, float)) or math.isnan(raw) else f"{v:.3f}"
            if second is not None:
                text += f" / {num(second.get(c)):.2f}"
            ax.text(max(v, 0) + 0.01, y, text, va="center", fontsize=7)
        ax.set_xlim(min(0.0, min(vals, default=0.0)), max(1.0, max(vals, default=0.0) * 1.1))
        ax.invert_yaxis()
        ax.tick_params(labelsize=7)
        ax.set_title(f"{name}\n{overall}", fontsize=9)
    kind = "tracking" if renderer.tracking else "detection"
    n_boxes = sum(len(f) for f in frames)
    fig.suptitle(title or f"{scene.name}: {kind} results, {num_frames} frames, {n_boxes} boxes", fontsize=11)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
