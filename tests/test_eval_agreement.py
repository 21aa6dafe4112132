"""pfjax eval == the official nuScenes devkit (1.2.0 + motmetrics 1.4.0), submission by submission.

All devkit evaluations run in ONE devkit process (module fixture); each test compares one
submission: every float to 1e-6 (MOTP / AMOTP: 1e-5, see DISTANCE_MEANS), every count exactly, NaN where
the devkit has NaN.
Worlds: a generated one (``pfjax.world.generate``, 2 val scenes) and the hand-made one of
``test_eval_helpers`` (bicycle rack, train scene beside val, objects beyond range).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from test_eval_helpers import detection_submission, gt_records, make_world, tracking_submission

COUNTS = {"gt", "tp", "mt", "ml", "fp", "fn", "ids", "frag"}

TRACKING_CASES = {
    "perfect": dict(),
    "noise_0.2": dict(noise=0.2),
    "noise_0.7": dict(noise=0.7),
    "noise_1.5": dict(noise=1.5),
    "dropped_boxes": dict(drop_box=0.3),
    "dropped_tracks": dict(drop_track=0.3),
    "truncated_tracks": dict(truncate=True),
    "id_splits": dict(split_ids=True),
    "id_swaps": dict(swap_ids=True, noise=0.3),
    "fp_low": dict(fp=60, fp_score=(0.0, 0.2)),
    "fp_high": dict(fp=60, fp_score=(0.8, 1.0)),
    "zero_points": dict(zero_pts=True),
    "mixed": dict(noise=0.6, drop_box=0.15, drop_track=0.1, swap_ids=True, fp=40, fp_score=(0.0, 1.0),
                  zero_pts=True, wrong_class=0.05, score_noise=0.4),
}
HAND_CASES = {"hand_zero_points": dict(zero_pts=True), "hand_mixed": TRACKING_CASES["mixed"],
              "hand_nearly_empty": dict(drop_box=0.97), "hand_no_cars": dict(noise=0.3, drop_class="car"),
              "hand_custom_split": dict(noise=0.4, swap_ids=True, fp=10, int_ids=True)}
SPLIT = {"hand_custom_split": "mysplit"}
DETECTION_CASES = {"det_perfect": dict(), "det_noisy": dict(noise=0.5, fp=40, drop=0.2, wrong_attr=0.3)}


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """{case: (pfjax summary, devkit summary)} for every submission."""
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.devkit import devkit_evaluate
    from pfjax.eval.tracking import evaluate_tracking
    from pfjax.world import generate

    tmp = tmp_path_factory.mktemp("eval_agreement")
    gen_root = tmp / "gen"
    generate(gen_root, scenes=0, val_scenes=2, samples=4, seed=3, resolution=(64, 36), difficulty="easy",
             progress=False)
    worlds = {"gen": (gen_root, "v1.0-trainval"), "hand": make_world(tmp / "hand", n_val=2, samples=6, objects=10)}
    cases = []  # (name, world, task, submission)
    hand_root, version = worlds["hand"]
    (hand_root / version / "splits.json").write_text(json.dumps({"mysplit": ["scene-0003", "scene-0001"]}))
    for w, table in (("gen", TRACKING_CASES), ("hand", HAND_CASES)):
        for i, (name, kw) in enumerate(table.items()):
            tb, tokens, recs = gt_records(*worlds[w], split=SPLIT.get(name, "val"))
            cases.append((name, w, "tracking", tracking_submission(tokens, recs, np.random.default_rng(i), **kw)))
        tb, tokens, recs = gt_records(*worlds[w])
        for i, (name, kw) in enumerate(DETECTION_CASES.items()):
            sub = detection_submission(tokens, recs, tb, np.random.default_rng(100 + i), **kw)
            cases.append((f"{name}_{w}", w, "detection", sub))
    jobs = []
    for name, w, task, sub in cases:
        path = tmp / f"{name}.json"
        path.write_text(json.dumps(sub))
        jobs.append(dict(dataroot=worlds[w][0], version=worlds[w][1], split=SPLIT.get(name, "val"), task=task,
                         results=path,
                         out=tmp / f"devkit_{name}"))
    dk = devkit_evaluate(jobs, tmp, workers=2)
    print({c[0]: round(d["_wall_s"], 2) for c, d in zip(cases, dk)})
    out = {}
    for (name, w, task, _), job, d in zip(cases, jobs, dk):
        fn = evaluate_tracking if task == "tracking" else evaluate_detection
        out[name] = (fn(job["dataroot"], job["version"], job["split"], job["results"]), d)
    return out


# The devkit's distances are sqrt(|x|^2 - 2 x.y + |y|^2) with a BLAS x.y (sklearn); pfjax does the
# same NumPy operations, but whether the kernel fuses multiply-adds depends on the CPU and the NumPy
# build, and for boxes on their GT far from the origin that rounding noise is the whole distance
# (hand world: MOTP ~1.7e-3 m of noise, 1.7e-6 apart on the AMD EPYC box). Distance means get 1e-5.
DISTANCE_MEANS = {"motp", "amotp"}


def _same(a, b, exact: bool, tol: float = 1e-6) -> bool:
    a = float("nan") if a is None else a
    b = float("nan") if b is None else b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b if exact else abs(a - b) <= tol


def _compare(ours: dict, theirs: dict, path=""):
    """Recursively compare; list every mismatch."""
    bad = []
    for k, v in theirs.items():
        if k in ("eval_time", "meta", "cfg", "_wall_s", "_load_s"):
            continue
        assert k in ours, f"missing key {path}{k}"
        if isinstance(v, dict):
            bad += _compare(ours[k], v, f"{path}{k}.")
        else:
            metric = path.split(".")[1] if path.startswith("label_metrics.") else k
            if not _same(ours[k], v, exact=metric in COUNTS, tol=1e-5 if metric in DISTANCE_MEANS else 1e-6):
                bad.append(f"{path}{k}: pfjax {ours[k]!r} devkit {v!r}")
    return bad


@pytest.mark.parametrize("case", list(TRACKING_CASES) + list(HAND_CASES))
def test_tracking_equals_devkit(evaluated, case):
    ours, theirs = evaluated[case]
    assert set(theirs) - {"_wall_s", "_load_s"} == set(ours) - {"_metric_data"}
    bad = _compare(ours, theirs)
    assert not bad, "\n".join(bad)
    assert ours["cfg"] == theirs["cfg"] and ours["meta"] == theirs["meta"]
    lm = ours["label_metrics"]
    for c in lm["gt"]:
        if not math.isnan(lm["ids"][c]):  # NaN: no recall threshold reached (worst values)
            assert lm["gt"][c] == lm["tp"][c] + lm["fn"][c] + lm["ids"][c]


@pytest.mark.parametrize("case", [f"{n}_{w}" for w in ("gen", "hand") for n in DETECTION_CASES])
def test_detection_equals_devkit(evaluated, case):
    ours, theirs = evaluated[case]
    assert set(theirs) - {"_wall_s", "_load_s"} == set(ours) - {"_metric_data"}
    ours = dict(ours, label_aps={c: {str(t): ap for t, ap in d.items()} for c, d in ours["label_aps"].items()})
    bad = _compare(ours, theirs)
    assert not bad, "\n".join(bad)
    assert ours["cfg"] == theirs["cfg"] and ours["meta"] == theirs["meta"]


def test_cases_differ(evaluated):
    """The submissions really exercise different behaviour (not ten copies of one result)."""
    amota = {c: evaluated[c][0]["amota"] for c in TRACKING_CASES}
    assert amota["perfect"] == 1.0
    assert len({round(v, 9) for v in amota.values()}) >= 9
    assert evaluated["id_swaps"][0]["ids"] > 0 and evaluated["fp_high"][0]["fp"] > 0


def test_empty_submission(tmp_path):
    """The devkit cannot evaluate a submission without boxes (it needs one to see the box type);
    pfjax gives the worst values: AMOTA 0, AMOTP 2, recall 0."""
    from pfjax.eval.tracking import evaluate_tracking

    root, version = make_world(tmp_path, n_val=1, samples=4, objects=6)
    tb, tokens, recs = gt_records(root, version)
    s = evaluate_tracking(root, version, "val", {"meta": {}, "results": {t: [] for t in tokens}})
    assert s["amota"] == 0.0 and s["amotp"] == 2.0 and s["recall"] == 0.0 and s["tp"] == 0
