"""`pfjax viz` and pfjax.viz drawing: mp4 + png of a GT-built results file, box projection behaviour."""
import json

import cv2
import numpy as np
import pytest

from pfjax import cli
from pfjax.viz import draw

TILE = 160


def _gt_results(scenes, forecast=True, tracking=True):
    """A results dict built from the loader's GT (tracking_id = instance token), global frame."""
    from pfjax.classes import DETECTION_CLASSES
    from pfjax.eval.export import boxes_to_global

    res = {}
    for sc in scenes:
        for t, tok in enumerate(sc.sample_tokens):
            m = sc.gt_mask[t]
            g = boxes_to_global(sc.gt_boxes[t][m], sc.l2g[t])
            ids, labels = sc.gt_ids[t][m], sc.gt_labels[t][m]
            fut, fmask = sc.gt_future[t][m], sc.gt_future_mask[t][m]
            boxes = []
            for i in range(int(m.sum())):
                b = dict(sample_token=tok, translation=g["translation"][i].tolist(), size=g["size"][i].tolist(),
                         rotation=g["rotation"][i].tolist(), velocity=g["velocity"][i].tolist())
                name = DETECTION_CLASSES[labels[i]]
                if tracking:
                    b.update(tracking_id=sc.instance_tokens[ids[i]], tracking_name=name, tracking_score=1.0)
                else:
                    b.update(detection_name=name, detection_score=1.0, attribute_name="")
                if forecast:
                    f = fut[i][fmask[i]][:6]
                    f3 = np.concatenate([f, np.zeros((len(f), 1))], axis=1)
                    b["forecast"] = (f3 @ sc.l2g[t][:3, :3].T + sc.l2g[t][:3, 3])[:, :2].tolist()
                boxes.append(b)
            res[tok] = boxes
    return {"meta": {"use_camera": True}, "results": res}


@pytest.fixture(scope="module")
def viz_scene(tiny_world):
    from pfjax.viz.cli import load_scene_by_name

    root, version = tiny_world
    scene = load_scene_by_name(root, version, "scene-0001", tile_width=TILE)
    return root, version, scene


@pytest.fixture(scope="module")
def gt_results_file(viz_scene, tmp_path_factory):
    root, version, scene = viz_scene
    path = tmp_path_factory.mktemp("viz") / "gt_results.json"
    path.write_text(json.dumps(_gt_results([scene])))
    return path


def test_viz_cli_writes_mp4_with_all_frames_and_png(viz_scene, gt_results_file, tmp_path):
    root, version, scene = viz_scene
    out = tmp_path / "out"
    rc = cli.main(["viz", "--dataroot", str(root), "--version", version, "--results", str(gt_results_file),
                   "--scene", scene.name, "--out", str(out), "--max-frames", "4", "--tile-width", str(TILE),
                   "--no-progress"])
    assert rc == 0
    cap = cv2.VideoCapture(str(out / f"{scene.name}.mp4"))
    assert cap.isOpened()
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    th = scene.images.shape[2]  # tile height at TILE wide
    w, h = 3 * TILE + 2 * th, 2 * th + 24  # 2 x 3 cameras + square BEV, header bar
    assert len(frames) == 4
    assert frames[0].shape == (h - h % 2, w - w % 2, 3)
    assert frames[0].std() > 10  # a picture, not a blank frame
    png = cv2.imread(str(out / f"{scene.name}.png"))
    assert png is not None and png.shape[0] > 200 and png.shape[1] > 400


def test_projected_box_paints_its_id_colour_at_its_centre(viz_scene, gt_results_file):
    from pfjax.viz.render import SceneRenderer

    _, _, scene = viz_scene
    r = SceneRenderer(scene, json.loads(gt_results_file.read_text()), tile_width=TILE)
    t, n = 2, list(scene.camera_names).index("CAM_FRONT")
    boxes = r.frames[t]
    m = scene.lidar2img[t, n].astype(np.float64)
    hc = boxes.center @ m[:3, :3].T + m[:3, 3]
    H, W = scene.images.shape[2:4]
    uv = hc[:, :2] / np.maximum(hc[:, 2:], 1e-6)
    inside = (hc[:, 2] > 1) & (uv[:, 0] > 5) & (uv[:, 0] < W - 5) & (uv[:, 1] > 5) & (uv[:, 1] < H - 5)
    assert inside.any()
    k = int(np.flatnonzero(inside)[np.argmin(hc[inside, 2])])  # the nearest such box is drawn on top
    img = r.cameras(t)["CAM_FRONT"]
    u, v = np.round(uv[k]).astype(int)
    patch = img[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3)
    color = draw.id_color(boxes.keys[k])
    assert boxes.colors[k] == color and draw.id_color(boxes.keys[k]) == color  # stable per id
    assert (patch == np.array(color)).all(axis=1).sum() >= 5
    # and the raw camera image did not have that colour there
    assert not (scene.images[t, n][v - 2:v + 3, u - 2:u + 3].reshape(-1, 3) == np.array(color)).all(axis=1).all()


def _camera():
    """A 320x180 pinhole camera at the LiDAR origin looking along +x (image x = -y, image y = -z)."""
    k = np.array([[200.0, 0, 160, 0], [0, 200.0, 90, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    lidar2cam = np.array([[0, -1.0, 0, 0], [0, 0, -1.0, 0], [1.0, 0, 0, 0], [0, 0, 0, 1]])
    return k @ lidar2cam, (320, 180)


def _boxes(center, size, yaw=0.0, key="7"):
    c = np.asarray([center], dtype=np.float64)
    return draw.FrameBoxes(center=c, size=np.asarray([size], dtype=np.float64), yaw=np.array([yaw]), keys=[key],
                           names=["car"], scores=np.ones(1), colors=[draw.id_color(key)], forecast=[None],
                           center_global=c)


def test_box_in_front_paints_centre_and_box_behind_is_not_drawn():
    m, (w, h) = _camera()
    img = draw.draw_camera(np.zeros((h, w, 3), np.uint8), m, _boxes((10, 0, 0), (2, 4, 1.5)))
    assert (img[88:93, 158:163] == np.array(draw.id_color("7"))).all()
    behind = draw.draw_camera(np.zeros((h, w, 3), np.uint8), m, _boxes((-10, 0, 0), (2, 4, 1.5)))
    assert behind.max() == 0
    assert draw.project_segment(m, np.array([-5.0, 1, 0]), np.array([-1.0, -1, 0]), w, h) is None


def test_box_crossing_the_camera_plane_is_clipped_not_mirrored():
    m, (w, h) = _camera()
    box = _boxes((0.0, 0.5, -0.5), (3, 30, 2))  # from 15 m behind to 15 m ahead of the camera
    img = draw.draw_camera(np.zeros((h, w, 3), np.uint8), m, box, labels=False)
    drawn = img.max(axis=2) > 0
    assert drawn.any()
    # every painted pixel lies near a densely sampled edge point that is in front of the camera
    from pfjax.geometry import box_corners, project_points

    corners = box_corners(box.center, box.size, box.yaw)[0]
    _, cd = project_points(m, corners)
    pts = []
    for i, j in draw.EDGES + draw.FRONT_CROSS:  # samples even in image space: uniform in inverse depth where depth varies
        da, db = cd[i], cd[j]
        if max(da, db) < draw.NEAR:
            continue
        if abs(db - da) < 1e-9:
            s = np.linspace(0, 1, 20000)
        else:
            lo, hi = max(min(da, db), draw.NEAR), max(da, db)
            s = (1 / np.linspace(1 / lo, 1 / hi, 20000) - da) / (db - da)
        pts.append(corners[i] + s[:, None] * (corners[j] - corners[i]))
    uv, depth = project_points(m, np.concatenate(pts))
    uv = np.round(uv[(depth >= draw.NEAR - 1e-9)]).astype(int)
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)]
    truth = np.zeros((h, w), np.uint8)
    truth[uv[:, 1], uv[:, 0]] = 1
    truth = cv2.dilate(truth, np.ones((7, 7), np.uint8)).astype(bool)
    assert not (drawn & ~truth).any()
    assert (cd < 0).any() and (cd > 1).any()  # the box really spans the camera plane


def test_detection_results_colour_by_class_and_forecasts_are_drawn(viz_scene):
    from pfjax.viz.render import SceneRenderer

    _, _, scene = viz_scene
    r = SceneRenderer(scene, _gt_results([scene], tracking=False, forecast=False), tile_width=TILE)
    f = r.frames[0]
    assert not r.tracking and len(f) and all(c == draw.class_color(n) for c, n in zip(f.colors, f.names))
    box = _boxes((0, 0, 0), (2, 4, 1.5), key="3")
    box.forecast = [np.array([[10.0, 0], [20.0, 0]])]
    bev = draw.draw_bev(box, size=200, range_m=50, forward=(1, 0), labels=False)
    col = np.array(draw.id_color("3"))
    # the forecast runs 10-20 m ahead: rows 60-80 of a 200 px, +-50 m image, centre column
    strip = bev[55:85, 96:105].reshape(-1, 3)
    assert (np.abs(strip.astype(int) - col).sum(axis=1) < 60).sum() >= 5


def test_viz_bad_scene_or_missing_samples_exit_2(viz_scene, gt_results_file, tmp_path, capsys):
    root, version, scene = viz_scene
    base = ["viz", "--dataroot", str(root), "--version", version, "--out", str(tmp_path), "--no-progress"]
    rc = cli.main(base + ["--results", str(gt_results_file), "--scene", "scene-9999"])
    err = capsys.readouterr().err
    assert rc == 2 and "scene-9999" in err and len(err.strip().splitlines()) == 1
    data = json.loads(gt_results_file.read_text())
    data["results"].pop(scene.sample_tokens[3])
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps(data))
    rc = cli.main(base + ["--results", str(partial), "--scene", scene.name])
    err = capsys.readouterr().err
    assert rc == 2 and "lack 1 of" in err and scene.sample_tokens[3] in err


def test_gt_in_camera_views_and_the_bev_legend(viz_scene, gt_results_file):
    """--gt draws the ground truth (grey) into the camera views; the bird's-eye view carries a key in its
    bottom-left corner naming what a tracking picture shows (ego, ground truth, id colour, trail, forecast)."""
    from pfjax.viz.render import SceneRenderer

    _, _, scene = viz_scene
    results = json.loads(gt_results_file.read_text())
    empty = {tok: [] for tok in scene.sample_tokens}
    t = 2
    plain = SceneRenderer(scene, empty, tile_width=TILE).cameras(t)
    with_gt = SceneRenderer(scene, empty, tile_width=TILE, gt_cameras=True).cameras(t)
    changed = sum(int((with_gt[c] != plain[c]).any(-1).sum()) for c in plain)
    assert changed > 50
    grey = sum(int((with_gt[c] == np.array(draw.GT_COLOR)).all(-1).sum()) for c in plain)
    assert grey > 20   # the changes are the GT colour's wire frames
    r = SceneRenderer(scene, results, tile_width=TILE)
    assert r.tracking
    with_key, no_key = r.bev(t, size=480), r.bev(t, size=480, legend=False)
    diff = (with_key != no_key).any(-1)
    rows, cols = np.nonzero(diff)
    assert diff.sum() > 500 and rows.min() > 480 - 5 * 15 - 20 and cols.max() < 240   # bottom-left only
