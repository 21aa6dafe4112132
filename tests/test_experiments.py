"""experiments/common.py: the experiment runner adds nothing to what `pfjax track` + `pfjax eval` give."""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
import common  # noqa: E402

# A random model's scores are ~0.01: birth and emit everything so the metrics are not all empty.
CONFIG = "tiny:record_threshold=0.0,output_threshold=0.0"


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, float):
        return a == pytest.approx(b, rel=1e-9, abs=1e-12)
    return a == b


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A training-run layout (config.json + checkpoints/7/params) holding a random tiny model.
    models.init of plain "tiny" (the compile other tests share); CONFIG differs in tracker fields only."""
    import jax
    import orbax.checkpoint as ocp

    from pfjax import models

    params = models.init(jax.random.PRNGKey(0), common.make_config("tiny"))
    run = tmp_path_factory.mktemp("run")
    (run / "config.json").write_text(json.dumps(dict(config_name=CONFIG, config=dict(name="tiny"))))
    ckpt = ocp.StandardCheckpointer()
    ckpt.save((run / "checkpoints" / "7" / "params").absolute(), params)
    ckpt.wait_until_finished()
    return run, params


def test_evaluate_model_equals_pfjax_track_and_eval(tiny_world, run_dir, tmp_path, capsys):
    from pfjax import cli

    root, version = tiny_world
    run, _ = run_dir
    ours = tmp_path / "ours.json"
    s = common.evaluate_model(run, None, root, version, "val", out_json=ours, progress=False, return_outputs=True)
    assert s["step"] == 7 and s["config"]["tracker"]["record_threshold"] == 0.0   # the recorded config
    assert s["num_boxes"] > 0 and len(s["_outputs"]) == len(s["_scenes"]) == 2
    # Same submission as the tracker CLI on the same checkpoint.
    theirs = tmp_path / "theirs.json"
    assert cli.main(["track", "--checkpoint", str(run), "--config", CONFIG, "--dataroot", str(root),
                     "--version", version, "--split", "val", "--out", str(theirs), "--no-progress"]) == 0
    assert json.loads(ours.read_text())["results"] == json.loads(theirs.read_text())["results"]
    # Same metrics as `pfjax eval` on that file.
    capsys.readouterr()
    assert cli.main(["eval", "--dataroot", str(root), "--version", version, "--split", "val",
                     "--results", str(ours), "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)
    keys = [k for k in ref if k not in ("eval_time", "meta")]
    assert {"amota", "amotp", "ids", "label_metrics"} <= set(keys)
    assert all(_same(s[k], ref[k]) for k in keys), [k for k in keys if not _same(s[k], ref[k])]
    # The scene cache: another config of the same image size reuses the loaded scenes.
    assert common.load_split(root, version, "val", common.make_config("tiny")) is s["_scenes"]


def test_load_model_prunes_inference_time_switches(run_dir):
    """A run's params are read with its recorded config; prediction=False drops the motion head."""
    import jax

    run, params = run_dir
    assert common.recorded_config(run / "checkpoints" / "7") == CONFIG
    same, step = common.load_model(run, common.make_config(CONFIG))
    assert step == 7
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(params)))
    velo, _ = common.load_model(run, common.make_config(CONFIG, dict(prediction=False)))
    assert "motion_head" in params and set(velo) == set(params) - {"motion_head"}
    # ":field=value" overrides the recorded config, as `pfjax track --config ":..."` does.
    cfg = common.make_config(":max_age=3", default=common.recorded_config(run))
    assert (cfg.tracker.max_age, cfg.tracker.record_threshold, cfg.tracker.output_threshold) == (3, 0.0, 0.0)


def random_model_args(workdir, config, tiny_world):
    """Saves one checkpoint of a randomly initialised ``config`` model as a training workdir ->
    the --checkpoint / --config / --dataroot / --version arguments of the model-reading scripts."""
    import jax
    import orbax.checkpoint as ocp

    from pfjax import models

    params = models.init(jax.random.PRNGKey(0), common.make_config(config))
    (workdir / "config.json").write_text(json.dumps(dict(config_name=config)))
    ckpt = ocp.StandardCheckpointer()
    ckpt.save((workdir / "checkpoints" / "1" / "params").absolute(), params)
    ckpt.wait_until_finished()
    root, version = tiny_world
    return ["--checkpoint", str(workdir), "--config", config, "--dataroot", str(root), "--version", version]


def test_sampling_signal_reads_out_the_2d_head(tiny_world, tmp_path, capsys):
    """experiments/sampling_signal.py on a random tiny model with the aux 2-D head: its three lines."""
    import sampling_signal

    args = random_model_args(tmp_path, "tiny:aux_2d=True,point_sampling=True", tiny_world)
    assert sampling_signal.main(args + ["--frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "AUC of the model's score" in out and "at the box centre" in out and "2-D head depth at" in out
    assert sampling_signal.auc(np.array([0.1, 0.2, 0.9, 0.8]), np.array([False, False, True, True])) == 1.0


def test_record_threshold_tunes_on_one_split_and_reports_another(tiny_world, tmp_path, capsys):
    """experiments/record_threshold.py: the tuning rule, and the table (tuning rows + eval rows)."""
    import record_threshold as rt

    assert rt.choose([0.2, 0.3, 0.4], [0.1, 0.3, 0.2]) == 0.3
    assert rt.choose([0.2, 0.3, 0.4, 0.5], [0.0, 0.0, 0.0, 0.0]) == 0.4    # a tie: the released value
    assert rt.choose([0.2, 0.35, 0.5], [0.1, 0.1, 0.0]) == 0.35
    args = random_model_args(tmp_path, "tiny:output_threshold=0.0", tiny_world)
    root = args[args.index("--dataroot") + 1]
    assert rt.main(args + ["--tune-dataroot", root, "--thresholds", "0.0,0.4", "--out-dir", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "record_threshold.json").read_text())["rows"]
    chosen = json.loads((tmp_path / "record_threshold.json").read_text())["meta"]["chosen"]
    assert [r["split"].split()[0] for r in rows[:2]] == ["tune", "tune"] and chosen in (0.0, 0.4)
    assert {r["row"] for r in rows[2:]} == {f"record_threshold={chosen}", "record_threshold=0.4"}
    assert rows[0]["num_boxes"] >= rows[1]["num_boxes"]     # a lower threshold births at least as many


def test_recorded_name_reads_a_training_run_and_a_shipped_model(tmp_path):
    """A run's config.json has config_name (or a config dict); a shipped model's has its config as a string
    (experiments/forecasting.py on experiments/models/centre_f3 failed on it)."""
    run, shipped = tmp_path / "run", tmp_path / "model"
    (run / "checkpoints" / "5").mkdir(parents=True)
    shipped.mkdir()
    (run / "config.json").write_text(json.dumps({"config_name": "tiny_f3:max_age=3", "config": {"name": "tiny_f3"}}))
    (shipped / "config.json").write_text(json.dumps({"config": "centre_f3:key_stride=32", "format": "pfjax-model-1"}))
    assert common.recorded_name(run / "checkpoints" / "5") == "tiny_f3:max_age=3"
    assert common.recorded_name(shipped) == "centre_f3:key_stride=32"
    (run / "config.json").write_text(json.dumps({"config": {"name": "tiny_f3"}}))
    assert common.recorded_name(run) == "tiny_f3"


def test_add_parts_keeps_the_trained_arrays_and_initialises_the_new_parts(tmp_path, capsys):
    import add_parts
    import jax
    from flax.traverse_util import flatten_dict
    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.models.export import save_model
    from pfjax.models.load import load_model

    params = models.init(jax.random.PRNGKey(3), get_config("tiny"))
    save_model(params, "tiny", tmp_path / "m")
    assert add_parts.main(["--checkpoint", str(tmp_path / "m"), "--options", "past_positions=True,history_smoothing=True",
                           "--out", str(tmp_path / "out")]) == 0
    m = load_model(tmp_path / "out")
    assert m.cfg.model.past_positions and m.cfg.model.history_smoothing
    old, new = flatten_dict(jax.device_get(params)), flatten_dict(m.params)
    assert all(np.array_equal(new[k], v) for k, v in old.items())
    assert {k[0] for k in set(new) - set(old)} == {"past_position_embedding", "history_smoothing"}
    assert m.info["fresh_parts"] and "arrays from" in capsys.readouterr().out


def test_config_string_adds_overrides_to_a_name_with_or_without_its_own():
    assert common.config_string("f3", dict(max_age=3)) == "f3:max_age=3"
    assert common.config_string("f3:prediction=False", dict(total_steps=5)) == "f3:prediction=False,total_steps=5"
    assert common.config_string("f3", {}) == "f3"
    assert common.make_config(common.config_string("tiny:max_age=2", dict(extension=False))).tracker.max_age == 2


def test_detection_f1_candidate_precision_counts_hits_duplicates_and_misses(tiny_world, tmp_path, capsys):
    """experiments/detection_f1.py: greedy by score, one GT per box within 2 m, same class only."""
    import detection_f1

    gt_xy, gt_label = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]), np.array([0, 0, 1])
    pred_xy = np.array([[0.5, 0.0], [0.0, 0.8], [10.0, 5.0], [20.0, 0.0], [9.0, 0.0], [0.0, 0.1]])
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.1])
    label = np.array([0, 0, 0, 0, 0, 0])
    n, hits, dups, d = detection_f1.candidate_precision(pred_xy, score, label, gt_xy, gt_label, 0, 0.3)
    # above 0.3: (0.5,0) hit GT0; (0,0.8) duplicate of GT0; (10,5) miss (5 m); (20,0) is class-0 but GT2 is
    # class 1: miss (10 m from GT1); (9,0) hit GT1. The 0.1 box is below the threshold.
    assert (n, hits, dups) == (5, 2, 1)
    assert np.allclose(d, [0.5, 0.8, 5.0, 10.0, 1.0])
    assert detection_f1.candidate_precision(pred_xy, score, label, gt_xy[:0], gt_label[:0], 0, 0.3)[:3] == (5, 0, 0)
    args = random_model_args(tmp_path, "tiny", tiny_world)
    assert detection_f1.main(args + ["--candidate-threshold", "0.0", "--candidates-vs-all-gt"]) == 0
    out = capsys.readouterr().out
    assert out.count("car boxes above 0.0:") == 2 and "pedestrian boxes above 0.0:" in out and "mAP" in out
    assert "pedestrian precision at recall 0.1:" in out


def test_detection_f1_precision_report_reads_the_2m_curve_at_each_recall():
    import detection_f1

    prec = np.linspace(1.0, 0.0, 101)                                   # precision 1 - recall
    md = {f"{c}:2.0": {"precision": prec.tolist()} for c in ("car", "pedestrian")}
    md["car:2.0"] = {"precision": (prec * 0.5).tolist()}
    out = detection_f1.precision_report({"_metric_data": md})
    assert "car precision at recall 0.1: 0.450, 0.2: 0.400, 0.3: 0.350" in out
    assert "pedestrian precision at recall 0.1: 0.900, 0.2: 0.800, 0.3: 0.700" in out


def test_track_precision_counts_lower_scoring_same_class_neighbours_as_duplicates():
    import track_precision

    def box(x, score, name="car"):
        return dict(translation=[x, 0.0, 0.0], tracking_score=score, tracking_name=name, size=[1, 1, 1])

    results = {"a": [box(0.0, 0.9), box(1.0, 0.8), box(1.2, 0.7, "pedestrian"), box(5.0, 0.6)],
               "b": [box(0.0, 0.5), box(0.5, 0.5)]}                # equal scores: neither outranks the other
    assert track_precision.duplicate_share(results, radius=1.5) == 1 / 6
    det = track_precision.as_detections(dict(meta={"use_camera": True}, results=results))
    assert det["results"]["a"][2]["detection_name"] == "pedestrian" and det["results"]["a"][0]["detection_score"] == 0.9


def test_track_fates_split_boxes_by_whether_the_track_was_born_on_an_object():
    import track_precision
    from pfjax.eval.gt import Box

    samples = {"s0": dict(scene_token="A", timestamp=0), "s1": dict(scene_token="A", timestamp=1),
               "s2": dict(scene_token="B", timestamp=0)}
    gt = {t: [Box(t, (0.0, 0.0, 0.0), (1, 1, 1), (1, 0, 0, 0), (0, 0), 5, "car", -1.0)] for t in samples}

    def box(x, tid, score=0.9, name="car"):
        return dict(translation=[x, 0.0, 0.0], tracking_score=score, tracking_name=name, tracking_id=tid)

    results = {"s1": [box(5.0, "1"), box(9.0, "2")],               # later frame first: sorted by timestamp
               "s0": [box(0.5, "1"), box(9.0, "2"), box(0.0, "3", 0.1), box(0.0, "4", name="pedestrian")],
               "s2": [box(0.0, "1")]}                              # same id, other scene: another track
    f = track_precision.track_fates(results, gt, samples, min_score=0.3)
    assert f["tracks"] == 4 and f["born_on_object"] == 2
    assert f[("on object", "true")] == 2 and f[("on object", "false")] == 1 and f[("false", "false")] == 3
    # born false: tracks "2" and "4", every box 0.9 ("3" has no box >= 0.3)
    assert f[("mean score", "false")] == pytest.approx((0.9, 0.9, 0.9))


def test_track_precision_mean_mode_scores_each_box_with_its_tracks_mean():
    import track_precision

    samples = {"s0": dict(scene_token="A"), "s1": dict(scene_token="A"), "s2": dict(scene_token="B")}

    def box(tid, score):
        return dict(translation=[0.0, 0.0, 0.0], tracking_score=score, tracking_name="car", tracking_id=tid)

    results = {"s0": [box("1", 0.9), box("2", 0.3)], "s1": [box("1", 0.3)], "s2": [box("1", 0.5)]}
    assert track_precision.track_mean_scores(results, samples) == pytest.approx(
        {("A", "1"): 0.6, ("A", "2"): 0.3, ("B", "1"): 0.5})
    det = track_precision.as_detections(dict(meta={}, results=results), samples)["results"]
    assert [b["detection_score"] for b in det["s0"] + det["s1"] + det["s2"]] == pytest.approx([0.6, 0.3, 0.6, 0.5])


def test_track_drift_follow_ratio_and_distance_by_age():
    """An object walking 1 m per frame: a track that moves with it follows (ratio 1, distance 0);
    one born on it that stays put has ratio 0 and its distance grows by 1 m a frame; a track born
    far from any object is not counted."""
    import track_drift
    from pfjax.eval.gt import Box

    samples = {f"s{t}": dict(scene_token="A", timestamp=t * 500_000) for t in range(4)}
    gt = {f"s{t}": [Box(f"s{t}", (float(t), 0.0, 0.0), (1, 1, 1), (1, 0, 0, 0), (0, 0), 5, "pedestrian", -1.0,
                        tracking_id="walker")] for t in range(4)}

    def box(x, tid, score=0.9):
        return dict(translation=[x, 0.0, 0.0], tracking_score=score, tracking_name="pedestrian", tracking_id=tid,
                    velocity=[2.0, 0.0])

    results = {f"s{t}": [box(float(t) + 0.5, "follows"), box(0.0, "stays"), box(30.0, "false")] for t in range(4)}
    results["s0"].append(box(0.0, "late", score=0.1))          # born at s1 (its first box >= 0.3)
    results["s1"].append(box(1.0, "late"))
    tracks = track_drift.tracks_on_objects(results, gt, samples, min_score=0.3)
    assert sorted(k[1] for k in tracks) == ["follows", "late", "stays"]
    assert [tok for _, tok, _ in tracks[("A", "late")][2]] == ["s1"]
    instances = {tok: {g.tracking_id: tuple(g.translation[:2]) for g in boxes} for tok, boxes in gt.items()}
    one = lambda key: track_drift.drift_report({key: tracks[key]}, instances, max_age=4)["pedestrian"]   # noqa: E731
    f, s = one(("A", "follows")), one(("A", "stays"))
    assert f["follow"] == pytest.approx(1.0) and f["distance"] == pytest.approx([0.5] * 4) and f["within_2m"] == [1.0] * 4
    assert s["follow"] == pytest.approx(0.0) and s["distance"] == pytest.approx([0.0, 1.0, 2.0, 3.0])
    assert s["within_2m"] == [1.0, 1.0, 0.0, 0.0] and s["n"] == [1, 1, 1, 1] and s["steps"] == 3
    assert s["object_speed"] == pytest.approx(2.0) and s["decoded_speed"] == pytest.approx(2.0)
    both = track_drift.drift_report(tracks, instances, max_age=4)["pedestrian"]
    assert both["tracks"] == 3 and both["n"] == [3, 2, 2, 2]
    s = track_drift.track_summary(results, samples)     # 4 tracks, 14 boxes over 4 frames
    assert s["tracks"] == 4 and s["boxes_per_track"] == pytest.approx(14 / 4) and s["boxes_per_frame"] == 3.5
    assert s["score_quartiles"][1] == pytest.approx(0.9) and s["class_tracks"] == {"pedestrian": 4}


def test_track_drift_parked_vehicles_by_age_and_range():
    """A parked car 30 m ahead and a moving one 10 m ahead, each tracked 6 frames 1 m off then 0.2 m off: only the
    parked one counts, its young boxes in '<4' and the rest in '>=4', both at 20-50 m."""
    import track_drift

    def box(x, tid):
        return dict(translation=[x, 0.0, 0.0], tracking_score=0.9, tracking_name="car", tracking_id=tid)

    toks = [f"s{t}" for t in range(6)]
    tracks = {("A", "p"): ("car", "parked", [(t, tok, box(31.0 if t < 4 else 30.2, "p")) for t, tok in enumerate(toks)]),
              ("A", "m"): ("car", "moving", [(t, tok, box(11.0, "m")) for t, tok in enumerate(toks)]),
              ("A", "w"): ("pedestrian", "walker", [(t, tok, box(30.0, "w")) for t, tok in enumerate(toks)])}
    annotated = {tok: {"parked": (30.0, 0.0, 0.05), "moving": (10.0, 0.0, 5.0), "walker": (30.0, 0.0, 0.0)} for tok in toks}
    r = track_drift.parked_report(tracks, annotated, {tok: (0.0, 0.0) for tok in toks})
    assert r[("<4", "20-50")] == dict(median=pytest.approx(1.0), n=4)
    assert r[(">=4", "20-50")] == dict(median=pytest.approx(0.2), n=2)
    assert r[("<4", "0-20")]["n"] == 0 and np.isnan(r[("<4", "0-20")]["median"])


def test_track_drift_decoded_speed_by_what_the_object_does():
    """A walker (1.4 m/s) whose box decodes 0.1 m/s, a standing one decoding 0.3 m/s, a parked car decoding 0 and a box
    2 m from any GT (unmatched) or below the score threshold: each counts in its group only."""
    import track_drift

    def box(x, v, name="pedestrian", score=0.9):
        return dict(translation=[x, 0.0, 0.0], velocity=[v, 0.0], tracking_score=score, tracking_name=name)

    results = {"s0": [box(0.2, 0.1), box(10.0, 0.3), box(20.0, 0.0, "car"), box(32.0, 5.0), box(0.0, 9.0, score=0.1)]}
    annotated = {"s0": [("pedestrian", 0.0, 0.0, 1.4), ("pedestrian", 10.0, 0.0, 0.05), ("car", 20.0, 0.0, 0.0),
                        ("pedestrian", 30.0, 0.0, 1.0)]}
    r = track_drift.speed_report(results, annotated)
    assert r[("pedestrian", "walking")] == dict(decoded=pytest.approx(0.1), gt=pytest.approx(1.4), n=1)
    assert r[("pedestrian", "standing")] == dict(decoded=pytest.approx(0.3), gt=pytest.approx(0.05), n=1)
    assert r[("car", "parked")]["n"] == 1 and r[("car", "moving")]["n"] == 0


def test_over_seeds_gives_each_rows_mean_and_spread():
    rows = [dict(row="baseline", seed=0, variant="b", amota=0.30, ids=100.0, eval="-"),
            dict(row="baseline", seed=1, variant="b_s1", amota=0.34, ids=80.0, eval="-"),
            dict(row="+QR", seed=0, variant="q", amota=0.40, ids=float("nan"), eval="-"),
            dict(row="+QR", seed=1, variant="q_s1", amota=0.36, ids=60.0, eval="-")]
    got = {r["row"]: r for r in common.over_seeds(rows, keys=("amota", "ids"))}
    assert got["baseline"]["amota"] == pytest.approx(0.32) and got["baseline"]["amota_range"] == pytest.approx(0.04)
    assert got["baseline"]["ids"] == 90.0 and got["baseline"]["ids_range"] == 20.0 and got["baseline"]["seeds"] == 2
    assert got["+QR"]["ids"] == 60.0 and got["+QR"]["ids_range"] == 0.0   # a NaN seed is left out, not averaged
    assert "seed" not in got["+QR"] and list(got) == ["baseline", "+QR"]


def test_tbd_baselines_tunes_on_one_split_and_scores_another(tiny_world, tmp_path, capsys):
    """experiments/tbd_baselines.py end to end on a random tiny detector: detections of both splits, the
    threshold tuned on one, the table written with the paper's numbers beside it."""
    import tbd_baselines

    root, version = tiny_world
    args = random_model_args(tmp_path, "tiny", tiny_world)
    ckpt = args[args.index("--checkpoint") + 1]
    assert tbd_baselines.main(["--checkpoint", ckpt, "--config", "tiny", "--version", version,
                               "--tune-dataroot", str(root), "--tune-split", "train", "--eval-dataroot", str(root),
                               "--trackers", "greedy", "--thresholds", "0.0,0.5", "--k-det", "16",
                               "--workdir", str(tmp_path / "w"), "--out-dir", str(tmp_path / "r"), "--no-progress"]) == 0
    md = (tmp_path / "r" / "tbd_baselines.md").read_text()
    assert "greedy" in md and "CenterPoint" in md and "0.383" in md
    rows = json.loads((tmp_path / "r" / "tbd_baselines.json").read_text())["rows"]
    assert [r["tracker"] for r in rows] == ["greedy"] and rows[0]["threshold"] in (0.0, 0.5)


def _val_gt(tiny_world):
    """-> (Tables, val sample tokens, their detection GT boxes) of the tiny world."""
    from pfjax.eval.gt import Tables

    tables = Tables(*tiny_world)
    tokens = tables.split_sample_tokens("val")
    return tables, tokens, tables.load_gt(tokens, "detection")


def _box_from_gt(b, translation, score: float) -> dict:
    """A detection-submission box of GT box ``b`` (pfjax.eval.gt.Box) placed at ``translation``."""
    return dict(sample_token=b.sample_token, translation=[float(v) for v in translation], size=list(b.size),
                rotation=list(b.rotation), velocity=[0.0, 0.0], detection_name=b.name, detection_score=score,
                attribute_name=b.attribute_name)


def test_range_errors_splits_a_known_offset_into_radial_and_lateral(tiny_world):
    """Detections = the GT moved 1 m across the ego ray (sideways, so no box changes its range bin): lateral
    error 1 m, radial 0, AP 0 at 0.5 m and high at 2 m (not 1: moved boxes can take a neighbour's GT)."""
    import math

    import range_errors

    tables, tokens, gt = _val_gt(tiny_world)
    results = {}
    for tok in tokens:
        ego = np.asarray(tables.ego_translation[tok][:2])
        boxes = []
        for b in gt[tok]:
            xy = np.asarray(b.translation[:2])
            ray = (xy - ego) / max(np.linalg.norm(xy - ego), 1e-6)
            boxes.append(_box_from_gt(b, (*(xy + np.array([-ray[1], ray[0]])), b.translation[2]), 1.0))
        results[tok] = boxes
    rows = range_errors.range_report(tables, {"meta": {"use_camera": True}, "results": results}, "val")
    scored = [r for r in rows if r["gt"] > 0]
    assert scored
    for r in scored:
        assert abs(r["lateral_m"] - 1.0) < 1e-3 and r["radial_m"] < 1e-3, r
        assert r["recall_4m"] == 1.0 and r["ap"]["0.5"] == 0.0 and r["ap"]["4.0"] >= r["ap"]["2.0"] > 0.8, r
        assert not math.isnan(r["ap"]["4.0"])


def test_vehicle_report_reads_a_known_range_offset_with_its_sign(tiny_world):
    """Detections = the GT moved 1.5 m nearer along the ego ray: every class's matched share 1, median range
    error 1.5 m with sign -, lateral 0; boxes 7 m off are beyond the 6 m match (most GT left unmatched)."""
    import range_errors

    tables, tokens, gt = _val_gt(tiny_world)
    classes = sorted({b.name for bs in gt.values() for b in bs} & {"car", "truck", "bus", "trailer"})
    assert classes

    def moved(metres):
        results = {}
        for tok in tokens:
            ego = np.asarray(tables.ego_translation[tok][:2])
            results[tok] = []
            for b in gt[tok]:
                xy = np.asarray(b.translation[:2])
                ray = (xy - ego) / max(np.linalg.norm(xy - ego), 1e-6)
                results[tok].append(_box_from_gt(b, (*(xy + metres * ray), b.translation[2]), 1.0))
        return {"meta": {"use_camera": True}, "results": results}
    bins = ((0.0, 25.0), (25.0, 60.0))
    rows = [r for r in range_errors.vehicle_report(tables, moved(-1.5), "val", classes=classes, bins=bins) if r["gt"]]
    assert rows
    for r in rows:
        assert r["matched"] == 1.0 and abs(r["range_m"] - 1.5) < 1e-3 and abs(r["range_signed_m"] + 1.5) < 1e-3, r
        assert r["lateral_m"] < 1e-3, r
    far = [r for r in range_errors.vehicle_report(tables, moved(7.0), "val", classes=classes, bins=bins) if r["gt"]]
    assert all(r["matched"] < 0.5 for r in far), far    # only a neighbour's moved box within 6 m matches


def test_refinement_gap_reports_every_stage_and_measures_distance_like_scipy(tiny_world, tmp_path, capsys):
    """experiments/refinement_gap.py on a random tiny model with the centre head: one line per stage
    (reference, each decoder layer, refined) and the top-40 line; its distance is scipy's nearest xy distance."""
    from scipy.spatial.distance import cdist

    import refinement_gap
    from pfjax.configs import get_config

    args = random_model_args(tmp_path, "tiny:centre_head=True,num_proposals=4,point_sampling=True", tiny_world)
    refinement_gap.main(args + ["--frames", "2"])
    out = capsys.readouterr().out
    layers = get_config("tiny").model.num_decoder_layers
    stages = [ln.split()[0] for ln in out.splitlines()[1:] if "median gap" in ln or "no query" in ln]
    assert stages == ["reference"] + ["layer"] * layers + ["refined"], out
    assert "top-40 boxes by score per frame" in out
    rng = np.random.default_rng(0)
    c, g = rng.normal(0, 20, (30, 3)), rng.normal(0, 20, (7, 2))
    np.testing.assert_allclose(refinement_gap.gaps_to_gt(c, g), cdist(c[:, :2], g).min(1))


def _pinhole(f=100.0, cx=80.0, cy=40.0):
    """lidar2img [1, 4, 4] of a camera at the LiDAR origin looking along +x (x right = -y, y down = -z)."""
    k = np.array([[f, 0, cx, 0], [0, f, cy, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    r = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])
    return (k @ r)[None]


def test_centre_head_eval_lifts_the_best_slot_under_each_centre_back_to_the_box():
    """at_centres: the pair of every box in view (none for one behind the camera), the higher-scoring of
    the two slots under the centre, and that slot lifted to 3-D lands on the box when its depth and sub-cell
    offset are the true ones (the projection inverted by hand, independently of pfjax's geometry)."""
    import centre_head_eval as che
    from pfjax.models.centre_head import DEPTH, OFFSET

    stride, h, w = 8, 10, 20
    lidar2img = _pinhole()
    box = np.zeros((2, 10))
    box[0, [0, 1, 4]] = 20.0, 3.0, 0.5       # in view: u = 80 - 100 * 3 / 20 = 65, v = 40 - 100 * 0.5 / 20 = 37.5
    box[1, [0, 1, 4]] = -10.0, 0.0, 0.0      # behind the camera
    u, v = 65.0, 37.5
    r, c = int(v // stride), int(u // stride)
    slots = np.full((1, h, w, 2, 20), -5.0)
    slots[0, r, c, 0, DEPTH] = np.log(5.0)                 # a worse-scoring slot with the wrong depth
    slots[0, r, c, 1, 0] = 5.0
    slots[0, r, c, 1, DEPTH] = np.log(20.0)
    slots[0, r, c, 1, OFFSET] = (u - (c + 0.5) * stride) / stride, (v - (r + 0.5) * stride) / stride
    g, depth, best, lifted = che.at_centres(slots, lidar2img, box, stride)
    assert g.tolist() == [0] and depth.tolist() == pytest.approx([20.0])
    np.testing.assert_array_equal(best, slots[0, r, c, 1][None])
    np.testing.assert_allclose(lifted, box[:1, [0, 1, 4]], atol=1e-4)


def test_centre_head_eval_miss_causes_split_every_box_once():
    """Each box is a hit or one of three misses: no image holds its centre, its centre slot lifts within
    the radius but was not proposed, or beyond it; the shares sum to 1."""
    import centre_head_eval as che

    gap = np.array([1.0, 3.0, 3.0, 3.0, 0.5])                 # hit, miss, miss, miss, hit
    slot_gap = np.array([0.5, np.inf, 1.0, 3.0, 9.0])          # the second box's centre is in no image
    m = che.miss_causes(gap, slot_gap, 2.0)
    assert m == pytest.approx(dict(hit=0.4, unseen=0.2, not_ranked=0.2, misplaced=0.2))
    assert sum(m.values()) == pytest.approx(1.0)


def test_centre_head_eval_runs_and_its_misses_account_for_the_recall(tiny_world, tmp_path, capsys):
    """experiments/centre_head_eval.py on a random tiny model with the centre head: depth, recall, the miss
    causes (hit + misses = 1 per range) and the image head's devkit scores, printed and written; with
    --frames the devkit is not run on a partial submission."""
    import centre_head_eval as che

    args = random_model_args(tmp_path, "tiny:centre_head=True,num_proposals=4,point_sampling=True", tiny_world)
    assert che.main(args + ["--out", str(tmp_path / "eval")]) == 0
    out = capsys.readouterr().out
    assert "proposal recall:" in out and "missed at 0-30 m" in out and "image head alone: mAP" in out, out
    assert (tmp_path / "eval" / "image_head_detection.json").is_file()
    res = json.loads((tmp_path / "eval" / "centre_head_eval.json").read_text())
    for b, m in res["proposal_misses"].items():
        if not math.isnan(m["hit"]):
            assert sum(m.values()) == pytest.approx(1.0), (b, m)
    assert res["proposal_misses"]["0-30 m"]["hit"] == pytest.approx(res["proposal_recall"]["0-30 m within 2 m"], nan_ok=True)
    assert che.main(args + ["--frames", "1", "--out", str(tmp_path / "part")]) == 0
    assert "image head alone: not scored" in capsys.readouterr().out
    assert not (tmp_path / "part" / "image_head_detection.json").exists()


def test_nms_sweep_applies_the_trackers_circle_nms_to_a_submission(tiny_world, tmp_path, capsys):
    """experiments/nms_sweep.py: on GT boxes plus a weaker copy 0.5 m away, per sample it keeps exactly
    what a plain greedy loop keeps (a copy goes at 1 m where its original stays), 0:0 keeps all, and it prints a row per candidate."""
    import nms_sweep

    _, tokens, gt = _val_gt(tiny_world)
    root, version = tiny_world
    results = {}
    for tok in tokens:
        results[tok] = []
        for b in gt[tok]:
            x, y, z = b.translation
            results[tok] += [_box_from_gt(b, b.translation, 0.9), _box_from_gt(b, (x + 0.5, y, z), 0.5)]
    sub = {"meta": {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
                    "use_external": False}, "results": results}
    n = sum(len(v) for v in results.values())
    assert n > 20
    assert sum(len(v) for v in nms_sweep.apply_nms(sub, (0.0,) * 10)["results"].values()) == n
    kept = nms_sweep.apply_nms(sub, (1.0,) * 10)["results"]
    for tok, boxes in results.items():
        boxes = sorted(boxes, key=lambda b: -b["detection_score"])
        xy = np.array([b["translation"][:2] for b in boxes]).reshape(-1, 2)
        names = [b["detection_name"] for b in boxes]
        ref = []
        for i in range(len(boxes)):
            if all(names[j] != names[i] or np.hypot(*(xy[i] - xy[j])) >= 1.0 for j in ref):
                ref.append(i)
        assert kept[tok] == [boxes[i] for i in ref], tok
        originals = {tuple(b["translation"]) for b in kept[tok] if b["detection_score"] == 0.9}
        copies = [b for b in kept[tok] if b["detection_score"] == 0.5]
        assert not any((b["translation"][0] - 0.5, *b["translation"][1:]) in originals for b in copies)
    path = tmp_path / "sub.json"
    path.write_text(json.dumps(sub))
    assert nms_sweep.main(["--results", str(path), "--dataroot", str(root), "--version", version, "--split", "val",
                           "--radii", "0:0", "1:1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["radii"] for r in rows] == ["0:0", "1:1"] and all(0 <= r["mean_ap"] <= 1 for r in rows)


def test_false_positives_classifies_each_box_once():
    """experiments/false_positives.py: one box of each kind, on hand-placed boxes."""
    from false_positives import classify

    from pfjax.eval.gt import Box

    def box(x, name, score=-1.0):
        return Box("s", (x, 0.0, 1.0), (1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0), 5, name, score)
    gt = [box(0.0, "car"), box(10.0, "pedestrian")]
    gt_all = gt + [box(30.0, "car")]                       # not scored (no points, say)
    pred = [box(13.0, "car", 0.6), box(0.5, "car", 0.9), box(1.0, "car", 0.8), box(0.3, "pedestrian", 0.7),
            box(30.5, "car", 0.5), box(100.0, "pedestrian", 0.4)]
    kinds, ordered, hit = classify(pred, gt, gt_all)
    assert [p.score for p in ordered] == [0.9, 0.8, 0.7, 0.6, 0.5, 0.4]
    assert kinds == ["hit", "duplicate", "wrong class", "misplaced", "unscored GT", "background"]
    assert hit.tolist() == [True, False]


def test_legs_curve_sums_speedrun_minutes_and_names_a_bad_row(tmp_path, capsys):
    import legs_curve

    chain = tmp_path / "legs.jsonl"
    chain.write_text("\n".join(json.dumps(dict(leg=str(i), cum_minutes=m, mAP=a, NDS=n))
                               for i, (m, a, n) in enumerate([(25, 0.06, 0.1), (85, 0.08, 0.16)], 1)) + "\n")
    run = tmp_path / "n0.jsonl"
    run.write_text("\n".join(json.dumps(dict(run=r, minutes=m, mAP=a, NDS=n))
                             for r, m, a, n in [("a", 35, 0.01, 0.02), ("b", 25, 0.1, 0.2)]) + "\n")
    out = tmp_path / "curve.png"
    assert legs_curve.main(["--chain", str(chain), "--speedrun", str(run), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "35 min mAP 0.010" in printed and "60 min mAP 0.100" in printed   # 35 + 25: the running sum
    assert "85 min mAP 0.080" in printed
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(dict(run="f3", minutes=10, AMOTA=0.0)) + "\n")
    with pytest.raises(SystemExit, match="bad.jsonl: row 'f3' is not a detection probe"):
        legs_curve.main(["--speedrun", str(bad), "--out", str(tmp_path / "x.png")])


def test_tbd_baselines_reads_a_shipped_model_folder(tmp_path):
    """A shipped-model folder (config.json + params.msgpack) resolves to itself and its recorded config string."""
    import tbd_baselines

    (tmp_path / "config.json").write_text(json.dumps(dict(config="tiny:num_queries=8")))
    (tmp_path / "params.msgpack").write_bytes(b"")
    assert tbd_baselines.resolve_checkpoint(tmp_path, None) == (tmp_path.resolve(), None, "tiny:num_queries=8")
    assert tbd_baselines.resolve_checkpoint(tmp_path, "f1")[2] == "f1"
