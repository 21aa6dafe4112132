"""CLEAR-MOT accumulation of one class at one score threshold, as motmetrics 1.4.0 does it.

Re-implements ``motmetrics.MOTAccumulator.update`` (what the nuScenes devkit calls per frame)
in NumPy/SciPy, keeping only the state its counted events depend on:

  1. every object whose last match ``m[o]`` is present this frame and still within 2 m keeps
     it (a MATCH), objects visited in GT order;
  2. the rest are assigned by ``scipy.optimize.linear_sum_assignment`` on the distance matrix
     with matched rows/columns and pairs >= 2 m removed and non-edges replaced by
     ``2 * r * (max|d| + 1) + 1`` (motmetrics' ``add_expensive_edges``); a pair whose object
     was last matched to another hypothesis is a SWITCH, else a MATCH;
  3. unassigned objects are MISSes, unassigned hypotheses FPs.

A frame is counted only when it has a GT or a prediction of the class (above threshold).
Distances are the devkit's ``sklearn.euclidean_distances`` (``|x|^2 - 2 x.y + |y|^2``) computed
with the same NumPy operations (``einsum`` row norms, a BLAS ``x @ y.T``), so its rounding noise
(~1e-5 m at 1 km from the origin) is kept; they agree bit for bit where both NumPy builds' BLAS
pick the same kernel (whether it fuses multiply-adds depends on the CPU: on the AMD EPYC box an
element-wise no-FMA replica differed in 8% of the distances, by up to 3e-5 m).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

MISS, MATCH, SWITCH = 0, 1, 2


def pairwise_distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[n, 2], [m, 2] -> [n, m] xy distances exactly as ``sklearn.metrics.pairwise.euclidean_distances``."""
    xx = np.einsum("ij,ij->i", x, x)[:, None]          # sklearn row_norms(X, squared=True)
    yy = np.einsum("ij,ij->i", y, y)[None, :]
    d = -2 * (x @ y.T)                                  # sklearn safe_sparse_dot(X, Y.T)
    d += xx
    d += yy
    np.maximum(d, 0, out=d)
    return np.sqrt(d)


def _assign(d: np.ndarray, valid: np.ndarray):
    """motmetrics ``lsa_solve_scipy``: expensive edges for non-edges, then drop them."""
    if valid.all():
        costs = d.copy()
    else:
        c = np.abs(d[valid]).max() + 1
        costs = np.where(valid, d, 2 * min(d.shape) * c + 1)
    rows, cols = linear_sum_assignment(costs)
    keep = valid[rows, cols]
    return rows[keep], cols[keep]


def accumulate(scenes: list, threshold: float | None) -> dict:
    """Events of one class over all scenes.

    scenes: list of scenes, each a list of frames ``(gt_ids [n] list[int], pred_ids [m] int array,
    pred_scores [m] float array, dist [n, m] float array with NaN at >= 2 m)``.
    threshold: keep predictions with ``score >= threshold``; None keeps all and also returns
    the scores of MATCHed predictions (``tp_scores``), which set the recall thresholds.
    """
    frames = matches = switches = fps = misses = 0
    dsum = []
    tp_scores = []
    objects = []  # per GT object: status per frame of its life (MISS / MATCH / SWITCH)
    for scene in scenes:
        last = {}      # motmetrics' ``m``: object -> hypothesis of its last match
        status_of = {}  # object -> list of statuses
        for gids, pids, pscores, dist in scene:
            if threshold is not None and len(pids):
                keep = pscores >= threshold
                if not keep.all():
                    pids, pscores, dist = pids[keep], pscores[keep], dist[:, keep]
            n, m = len(gids), len(pids)
            if n == 0 and m == 0:
                continue
            frames += 1
            status = [MISS] * n
            nmatched = 0
            if n and m:
                d = dist.copy()
                plist = pids.tolist()
                omatched = np.zeros(n, bool)
                hmatched = np.zeros(m, bool)
                if last:  # 1. keep previous matches (objects in GT order, first claim wins)
                    col = {h: j for j, h in enumerate(plist)}
                    for i, o in enumerate(gids):
                        j = col.get(last.get(o, -1), -1)
                        if j < 0 or hmatched[j] or not np.isfinite(d[i, j]):
                            continue
                        omatched[i] = hmatched[j] = True
                        status[i] = MATCH
                        dsum.append(d[i, j])
                        nmatched += 1
                        if threshold is None:
                            tp_scores.append(pscores[j])
                    if nmatched:
                        d[omatched, :] = np.nan
                        d[:, hmatched] = np.nan
                valid = np.isfinite(d)
                if valid.any():  # 2. Hungarian on the rest
                    rows, cols = _assign(d, valid)
                    for i, j in zip(rows.tolist(), cols.tolist()):
                        o, h = gids[i], plist[j]
                        if o in last and last[o] != h:
                            status[i] = SWITCH
                        else:
                            status[i] = MATCH
                            if threshold is None:
                                tp_scores.append(pscores[j])
                        last[o] = h
                        dsum.append(d[i, j])
                    nmatched += len(rows)
            fps += m - nmatched
            for o, st in zip(gids, status):
                status_of.setdefault(o, []).append(st)
            ns = status.count(SWITCH)
            nm = status.count(MATCH)
            matches += nm
            switches += ns
            misses += n - nm - ns
        objects.extend(status_of.values())
    return dict(num_frames=frames, num_matches=matches, num_switches=switches, num_false_positives=fps,
                num_misses=misses, dist_sum=float(np.sum(dsum)) if dsum else 0.0, objects=objects,
                tp_scores=tp_scores)


def clear_metrics(acc: dict) -> dict:
    """The devkit's per-threshold metrics (``MOT_METRIC_MAP`` values) from the events."""
    nm, ns, nfp, nmiss = acc["num_matches"], acc["num_switches"], acc["num_false_positives"], acc["num_misses"]
    nobj = nm + ns + nmiss
    ndet = nm + ns
    recall_m = nm / nobj
    den = recall_m * nobj
    motar = np.nan if den == 0 else max(0.0, 1 - ((nmiss + ns + nfp) - (1 - recall_m) * nobj) / den)
    mt = ml = frag = 0
    tid = lgd = 0.0
    missed = 0
    for s in acc["objects"]:  # statuses of one object; MISS == 0, so truthy = tracked
        n = len(s)
        tracked = n - s.count(MISS)
        ratio = tracked / n
        mt += ratio >= 0.8
        ml += ratio < 0.2
        if tracked == 0:
            missed += 1
            continue
        first = next(i for i, x in enumerate(s) if x)
        last = n - 1 - next(i for i, x in enumerate(reversed(s)) if x)
        frag += sum(1 for k in range(first + 1, last + 1) if not s[k] and s[k - 1])
        tid += first * 0.5
        gap = cur = 0
        for x in s:
            cur = 0 if x else cur + 1
            if cur > gap:
                gap = cur
        lgd += gap * 0.5
    nobjects = len(acc["objects"])
    matched = nobjects - missed
    return dict(
        gt=nobj, tp=nm, motar=motar, mota=max(0.0, 1.0 - (nmiss + ns + nfp) / nobj),
        motp=np.nan if ndet == 0 else acc["dist_sum"] / ndet, faf=nfp / acc["num_frames"] * 100,
        mt=int(mt), ml=int(ml), fp=nfp, fn=nmiss, ids=ns, frag=frag, recall=ndet / nobj,
        tid=np.nan if matched == 0 else tid / matched,
        lgd=np.nan if nobjects == 0 or matched == 0 else lgd / matched,
    )
