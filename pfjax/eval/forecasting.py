"""Motion forecasting metrics of the paper's Table e2e_prediction: ADE / FDE at 4 s on true-positive tracks.

    from pfjax.eval.forecasting import forecasting_metrics
    m = forecasting_metrics(scenes, outputs)       # scenes: list[SceneData], outputs: tracker outputs
    m["ade"], m["fde"], m["cv_ade"], m["cv_fde"], m["num_pairs"]

Definition (all in the LiDAR frame of the frame t the forecast is made in):
  * pairs: in each frame, valid predicted boxes of a tracking class with an id are matched to the
    GT boxes of the same class by Hungarian assignment on xy centre distance; a pair is a true
    positive when its distance is < ``match_dist`` (2 m, the tracking protocol's threshold);
  * a pair counts only when its GT has all ``horizon`` future centres (``gt_future_mask``), so
    every pair is scored over the full 4 s (8 keyframes at 2 Hz);
  * ADE = mean over pairs of the mean L2 error over the ``horizon`` steps between the predicted
    future centres (``forecast [K, F, 2]``, absolute xy, not displacements) and ``gt_future``;
    FDE = mean over pairs of the L2 error at step ``horizon``;
  * constant-velocity baseline on the same pairs: ``centre + velocity * (timestamp[t+k] -
    timestamp[t])`` with the tracker's own box centre and velocity (box code vx, vy); past the
    end of the scene (masked GT anyway) the step is 0.5 s * k;
  * miss rate: fraction of pairs with FDE > 2 m (model and baseline).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from pfjax.classes import TRACKING_LABELS


def _match(pred_xy, pred_lab, gt_xy, gt_lab, match_dist):
    """Hungarian per class on xy distance; pairs (pred index, gt index) closer than match_dist."""
    pairs = []
    for lab in np.unique(pred_lab):
        pi, gi = np.flatnonzero(pred_lab == lab), np.flatnonzero(gt_lab == lab)
        if len(pi) == 0 or len(gi) == 0:
            continue
        d = np.linalg.norm(pred_xy[pi, None] - gt_xy[None, gi], axis=-1)
        r, c = linear_sum_assignment(np.where(d < match_dist, d, 1e6))
        pairs += [(pi[a], gi[b]) for a, b in zip(r, c) if d[a, b] < match_dist]
    return pairs


def forecasting_metrics(scenes, outputs, horizon: int = 8, match_dist: float = 2.0) -> dict:
    """ADE / FDE (metres) of the tracker's forecasts and of a constant-velocity baseline; see module doc."""
    errs, cv_errs = [], []
    for scene, out in zip(scenes, outputs, strict=True):
        out = {k: np.asarray(v) for k, v in out.items()}
        ts = np.asarray(scene.timestamp, dtype=np.float64)
        T, nts = np.asarray(scene.gt_boxes).shape[0], len(ts)
        for t in range(T):
            steps = np.arange(1, horizon + 1)
            dt = np.where(t + steps < nts, ts[np.minimum(t + steps, nts - 1)] - ts[t], 0.5 * steps)
            lab = out["labels"][t].astype(int)
            keep = out["valid"][t].astype(bool) & np.isin(lab, TRACKING_LABELS) & (out["ids"][t] >= 0)
            gmask = scene.gt_mask[t] & np.isin(scene.gt_labels[t], TRACKING_LABELS)
            gmask &= scene.gt_future_mask[t][:, :horizon].all(-1) if scene.gt_future.shape[2] >= horizon else False
            pi, gi = np.flatnonzero(keep), np.flatnonzero(gmask)
            if len(pi) == 0 or len(gi) == 0:
                continue
            pb, gb = out["boxes"][t][pi].astype(np.float64), scene.gt_boxes[t][gi].astype(np.float64)
            for a, b in _match(pb[:, :2], lab[pi], gb[:, :2], scene.gt_labels[t][gi], match_dist):
                gt_fut = scene.gt_future[t][gi[b], :horizon].astype(np.float64)
                fc = out["forecast"][t][pi[a], :horizon].astype(np.float64)
                cv = pb[a, :2] + pb[a, 8:10] * dt[:, None]
                errs.append(np.linalg.norm(fc - gt_fut, axis=-1))
                cv_errs.append(np.linalg.norm(cv - gt_fut, axis=-1))
    if not errs:
        nan = float("nan")
        return dict(ade=nan, fde=nan, cv_ade=nan, cv_fde=nan, miss_rate=nan, cv_miss_rate=nan, num_pairs=0,
                    horizon=horizon)
    e, c = np.array(errs), np.array(cv_errs)
    return dict(ade=float(e.mean()), fde=float(e[:, -1].mean()), cv_ade=float(c.mean()), cv_fde=float(c[:, -1].mean()),
                miss_rate=float((e[:, -1] > 2.0).mean()), cv_miss_rate=float((c[:, -1] > 2.0).mean()),
                num_pairs=len(errs), horizon=horizon)
