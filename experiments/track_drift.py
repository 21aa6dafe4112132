"""Do tracks follow their objects? Inference-free (reads a tracking results JSON and the GT).

For every track whose first box (score >= ``--min-score``) lies within 2 m of a same-class GT
(the tracking protocol's class ranges), that GT instance is the track's object. Per class:

* the distance from the track's box to its object by track age (0 = birth frame), and the share
  within 2 m (the tracking protocol's match distance), where the object is still annotated;
* the **follow ratio**: the least-squares b in  (track step) = b x (object step)  over consecutive
  boxes of a track, global frame (1: the track moves with its object; 0: it stays where it was);
* the object's median speed and the track boxes' median decoded speed on the same steps.

Then the **decoded speeds** (issue 44): every box (score >= ``--min-score``) within 1.5 m of a same-class GT, by what
that GT does (the devkit's box velocity): pedestrians walking (>= 0.5 m/s) and standing (< 0.2 m/s), cars parked
(< 0.2 m/s) and moving; and the **parked vehicles** (issue 44): every box of a car / truck / bus / trailer track whose object is annotated
there standing (GT speed < 0.2 m/s), its xy distance to the object by track age (< 4 / >= 4 frames since birth) and
the object's range from the ego (0-20 / 20-50 m): a track that learns from its past settles closer as it ages.

First, over every track of the submission: how many tracks start, how many boxes each has, the boxes a
frame and their scores' quartiles (the count that fell by half in the f3 continuations, BENCHMARKS.md
"Scoring on 16-scene worlds").

    python experiments/track_drift.py --results R.json --dataroot worlds/val_s2 [--split val]

Result (2026-12-17, 2-vCPU AMD EPYC box), f3_sh step 450 (BENCHMARKS.md "Do the tracks follow their objects?") tracked on
val_s2 with record_threshold 0.3 (``pfjax track --checkpoint runs/f3_sh/checkpoints/450 --config
":record_threshold=0.3" --dataroot worlds/val_s2 --split val --out R.json``): pedestrians
(567 tracks born on one) are within 2 m of their object in 89% / 61% / 25% of the frames at age
1 / 3 / 7, follow ratio -0.02 over 5519 steps, object speed 0.98 m/s, decoded speed 0.01 m/s; cars
(82 tracks, most of them parked: median object speed 0.00 m/s) 56% / 23% / 2%, follow ratio 0.18.
The tracks stay where they were born while the pedestrians walk away: neither the decoded
velocity nor the forecast moves them, and the decoder does not re-localise them.
"""
from __future__ import annotations

import argparse
import collections

import numpy as np


def tracks_on_objects(results: dict, gt: dict, samples: dict, min_score: float = 0.3, radius: float = 2.0) -> dict:
    """(scene token, tracking_id) -> (class, GT instance, [(timestamp, sample token, box)] by time)
    for the tracks whose first box with score >= ``min_score`` is within ``radius`` m (xy) of a
    same-class GT box of ``gt`` (sample token -> [Box]); the instance is the nearest such box's.
    The track's boxes start at that first box."""
    boxes_of = collections.defaultdict(list)
    for tok, boxes in results.items():
        for b in boxes:
            boxes_of[(samples[tok]["scene_token"], b["tracking_id"])].append((samples[tok]["timestamp"], tok, b))
    out = {}
    for key, track in boxes_of.items():
        track.sort(key=lambda x: x[0])
        first = next((i for i, (_, _, b) in enumerate(track) if b["tracking_score"] >= min_score), None)
        if first is None:
            continue
        _, tok, b = track[first]
        same = [g for g in gt.get(tok, []) if g.name == b["tracking_name"]]
        if not same:
            continue
        d = np.linalg.norm(np.array([g.translation[:2] for g in same]) - np.array(b["translation"][:2]), axis=-1)
        if d.min() < radius:
            out[key] = (b["tracking_name"], same[int(np.argmin(d))].tracking_id, track[first:])
    return out


def track_summary(results: dict, samples: dict) -> dict:
    """Every track of a submission (results: sample token -> boxes) -> dict(tracks: ids started (per scene),
    boxes_per_track, boxes_per_frame, score_quartiles (25 / 50 / 75 %), and per class ``class_tracks``)."""
    length = collections.Counter((samples[tok]["scene_token"], b["tracking_id"], b["tracking_name"])
                                 for tok, boxes in results.items() for b in boxes)
    scores = [b["tracking_score"] for boxes in results.values() for b in boxes]
    return dict(tracks=len(length), boxes_per_track=float(np.mean(list(length.values()))) if length else 0.0,
                boxes_per_frame=len(scores) / max(len(results), 1),
                score_quartiles=[float(q) for q in np.percentile(scores, [25, 50, 75])] if scores else [],
                class_tracks=dict(collections.Counter(name for _, _, name in length)))


def drift_report(tracks: dict, instances: dict, max_age: int = 8) -> dict:
    """``tracks`` from ``tracks_on_objects``; ``instances``: sample token -> {instance: (x, y)} of
    every annotated GT (unfiltered, so an object that leaves the class range is still found) ->
    {class: dict(tracks, distance [max_age] (median, NaN where none), within_2m [max_age],
    n [max_age], follow, object_speed, decoded_speed, steps)}."""
    dist = collections.defaultdict(lambda: [[] for _ in range(max_age)])
    steps = collections.defaultdict(list)      # class -> [(object step xy, track step xy, dt s, decoded v xy)]
    count = collections.Counter()
    for name, inst, track in tracks.values():
        count[name] += 1
        pos = [instances.get(tok, {}).get(inst) for _, tok, _ in track]
        for age, ((_, _, b), p) in enumerate(zip(track[:max_age], pos)):
            if p is not None:
                dist[name][age].append(float(np.linalg.norm(np.subtract(p, b["translation"][:2]))))
        for (ta, _, ba), (tb, _, bb), pa, pb in zip(track, track[1:], pos, pos[1:]):
            if pa is not None and pb is not None:
                steps[name].append((np.subtract(pb, pa), np.subtract(bb["translation"][:2], ba["translation"][:2]),
                                    (tb - ta) / 1e6, np.asarray(bb.get("velocity", (0.0, 0.0))[:2], float)))
    out = {}
    for name in count:
        d = dist[name]
        s = steps[name]
        g = np.array([x[0] for x in s]).reshape(-1, 2)
        t = np.array([x[1] for x in s]).reshape(-1, 2)
        dt = np.array([x[2] for x in s])
        v = np.array([x[3] for x in s]).reshape(-1, 2)
        gg = float(np.sum(g * g))
        out[name] = dict(
            tracks=count[name], steps=len(s),
            distance=[float(np.median(a)) if a else float("nan") for a in d],
            within_2m=[float(np.mean(np.array(a) < 2.0)) if a else float("nan") for a in d],
            n=[len(a) for a in d],
            follow=float(np.sum(g * t) / gg) if gg > 0 else float("nan"),
            object_speed=float(np.median(np.linalg.norm(g, axis=1) / dt)) if len(s) else float("nan"),
            decoded_speed=float(np.median(np.linalg.norm(v, axis=1))) if len(s) else float("nan"))
    return out


VEHICLES = ("car", "truck", "bus", "trailer")
PARKED_RANGES = ((0.0, 20.0), (20.0, 50.0))


def parked_report(tracks: dict, annotated: dict, ego: dict, young: int = 4, standing: float = 0.2) -> dict:
    """``tracks`` from ``tracks_on_objects``; ``annotated``: sample token -> {instance: (x, y, speed m/s)} of every
    GT; ``ego``: sample token -> ego (x, y) -> {(age bin "<4" / ">=4", range bin "0-20" / "20-50"): dict(median,
    n)} over the vehicle tracks' boxes whose object stands there (NaN median where none)."""
    errors = collections.defaultdict(list)
    for name, inst, track in tracks.values():
        if name not in VEHICLES:
            continue
        for age, (_, tok, b) in enumerate(track):
            g = annotated.get(tok, {}).get(inst)
            if g is None or g[2] >= standing:
                continue
            r = float(np.linalg.norm(np.subtract(g[:2], ego[tok][:2])))
            rbin = next((f"{lo:g}-{hi:g}" for lo, hi in PARKED_RANGES if lo <= r < hi), None)
            if rbin is not None:
                errors[(f"<{young}" if age < young else f">={young}", rbin)].append(
                    float(np.linalg.norm(np.subtract(b["translation"][:2], g[:2]))))
    keys = [(a, f"{lo:g}-{hi:g}") for a in (f"<{young}", f">={young}") for lo, hi in PARKED_RANGES]
    return {k: dict(median=float(np.median(errors[k])) if errors[k] else float("nan"), n=len(errors[k])) for k in keys}


SPEED_GROUPS = (("pedestrian", "walking", 0.5, np.inf), ("pedestrian", "standing", 0.0, 0.2),
                ("car", "parked", 0.0, 0.2), ("car", "moving", 0.5, np.inf))


def speed_report(results: dict, annotated: dict, min_score: float = 0.3, radius: float = 1.5) -> dict:
    """results: sample token -> track boxes; annotated: sample token -> [(class, x, y, speed m/s)] -> {(class, group):
    dict(decoded=median decoded speed, gt=median GT speed, n)} for SPEED_GROUPS; each box is matched to the nearest
    same-class GT within ``radius`` m."""
    got = collections.defaultdict(list)
    for tok, boxes in results.items():
        for b in boxes:
            if b["tracking_score"] < min_score:
                continue
            same = [g for g in annotated.get(tok, []) if g[0] == b["tracking_name"]]
            if not same:
                continue
            d = np.hypot(*(np.array([g[1:3] for g in same]) - np.asarray(b["translation"][:2])).T)
            if d.min() >= radius:
                continue
            speed = same[int(np.argmin(d))][3]
            for cls, group, lo, hi in SPEED_GROUPS:
                if cls == b["tracking_name"] and lo <= speed < hi:
                    got[(cls, group)].append((float(np.hypot(*b.get("velocity", (0.0, 0.0))[:2])), speed))
    out = {}
    for cls, group, _, _ in SPEED_GROUPS:
        a = np.array(got[(cls, group)]).reshape(-1, 2)
        out[(cls, group)] = dict(decoded=float(np.median(a[:, 0])) if len(a) else float("nan"),
                                 gt=float(np.median(a[:, 1])) if len(a) else float("nan"), n=len(a))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", required=True, help="tracking results JSON (pfjax track --out)")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--min-score", type=float, default=0.3, help="a track is born at its first box with tracking_score >= this")
    p.add_argument("--max-age", type=int, default=8, help="ages reported (frames since birth)")
    args = p.parse_args(argv)

    from pfjax.eval.gt import Tables
    from pfjax.eval.tracking import CONFIG as TRACKING
    from pfjax.eval.validate import read_results

    data = read_results(args.results)["results"]
    tables = Tables(args.dataroot, args.version)
    every = tables.load_gt(list(data), "tracking")
    gt = tables.filter_boxes(every, TRACKING["class_range"])
    instances = {tok: {g.tracking_id: tuple(g.translation[:2]) for g in boxes} for tok, boxes in every.items()}
    tracks = tracks_on_objects(data, gt, tables.samples, args.min_score)
    report = drift_report(tracks, instances, args.max_age)
    s = track_summary(data, tables.samples)
    print(f"{args.results}: {s['tracks']} tracks started, {s['boxes_per_track']:.1f} boxes each, "
          f"{s['boxes_per_frame']:.1f} boxes a frame, score quartiles "
          + " / ".join(f"{q:.2f}" for q in s["score_quartiles"]) + f"; per class {s['class_tracks']}")
    print(f"{args.results}: tracks born within 2 m of an object (first box with score >= {args.min_score:g})")
    for name, r in sorted(report.items(), key=lambda kv: -kv[1]["tracks"]):
        print(f"{name}: {r['tracks']} tracks, follow ratio {r['follow']:.2f} over {r['steps']} steps, object speed "
              f"{r['object_speed']:.2f} m/s, decoded speed {r['decoded_speed']:.2f} m/s")
        print("  age:             " + " ".join(f"{a:5d}" for a in range(args.max_age)))
        print("  median distance: " + " ".join(f"{x:5.2f}" for x in r["distance"]))
        print("  within 2 m:      " + " ".join(f"{x:5.2f}" for x in r["within_2m"]))
    speed = {a["token"]: float(np.hypot(*tables.box_velocity(a))) for tok in every for a in tables.anns[tok]}
    annotated = {tok: {a["instance_token"]: (*a["translation"][:2], speed[a["token"]]) for a in tables.anns[tok]
                       if np.isfinite(speed[a["token"]])} for tok in every}   # (the devkit's box velocity)
    parked = parked_report(tracks, annotated, tables.ego_translation)
    names = {g.tracking_id: g.name for boxes in every.values() for g in boxes}
    speeds = speed_report(data, {tok: [(names[i], *v) for i, v in boxes.items() if i in names]
                                 for tok, boxes in annotated.items()}, args.min_score)
    print(f"{args.results}: decoded speed of the boxes within 1.5 m of a GT (score >= {args.min_score:g}), median")
    for (cls, group), r in speeds.items():
        print(f"  {cls} {group}: {r['decoded']:.2f} m/s (GT {r['gt']:.2f} m/s, {r['n']} boxes)")
    print(f"{args.results}: parked vehicles (car / truck / bus / trailer standing < 0.2 m/s), median xy distance (boxes)")
    for (age, rbin), r in parked.items():
        print(f"  track age {age:>3} frames, {rbin:>5} m: {r['median']:.2f} m ({r['n']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
