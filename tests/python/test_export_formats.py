"""synth's exports read by the field's own tools and by their documented formulas: pycocotools
for COCO (masks, boxes, keypoints under detectron2's +0.5), Mesh R-CNN's Pix3D projection, the
BOP format rules (bop_toolkit's loaders are not on PyPI, so their reading rules are applied here:
integer string keys, 16-bit depth * depth_scale = mm, binary PLY in mm), NOCS's loader steps."""

import json
import os
import re
import shutil

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import OpenEXR  # noqa: E402
import pytest  # noqa: E402
from pycocotools import mask as mask_api  # noqa: E402
from pycocotools.coco import COCO  # noqa: E402

# A box corner is hidden when the surface at its pixel is this much nearer (coco.rs).
HIDDEN_CORNER_TOLERANCE_M = 0.01
# Silhouettes rasterised from exported models against synth's rendered masks.
MIN_MASK_IOU = 0.98
# Size of the generated dataset.
N_IMAGES, WIDTH, HEIGHT = 6, 160, 120


# One object per image, and 2 to 4 per image occluding each other.
OBJECTS_PER_IMAGE = {"single": "1", "multi": "2..4"}


@pytest.fixture(scope="module", params=sorted(OBJECTS_PER_IMAGE))
def dataset(synth, tmp_path_factory, request):
    root = tmp_path_factory.mktemp("export") / "ds"
    existing = os.environ.get("SYNTH_EXPORT_TEST_DATASET")
    if existing:
        shutil.copytree(existing, root)
    else:
        synth("generate", "--category", "chair", "--n", N_IMAGES, "--size", f"{WIDTH}x{HEIGHT}",
              "--objects", OBJECTS_PER_IMAGE[request.param], "--out", root, "--quiet")
    for fmt in ("coco", "pix3d", "bop", "nocs"):
        synth("export", fmt, root, "--quiet")
    return root


def records(root):
    lines = (root / "annotations.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line]


def read_exr(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}


def read_png(path):
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert data is not None, path
    return data


def rasterise(points_uv, faces, width, height):
    """Pixels whose centres (i + 0.5, j + 0.5) lie inside or on a projected triangle, in numpy.
    (OpenCV's fillPoly also sets the pixels its outline touches, and one call over many
    triangles cancels overlapping ones, so it does not measure pixel-centre coverage.)"""
    canvas = np.zeros((height, width), bool)
    tris = points_uv[faces]
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    lo = np.ceil(tris.min(axis=1) - 0.5).astype(np.int64)
    hi = np.floor(tris.max(axis=1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [width - 1, height - 1])
    for k in np.flatnonzero((area != 0) & np.all(hi >= lo, axis=1)):
        xs = np.arange(lo[k, 0], hi[k, 0] + 1) + 0.5
        ys = np.arange(lo[k, 1], hi[k, 1] + 1) + 0.5
        px, py = np.meshgrid(xs, ys)
        inside = np.ones(px.shape, bool)
        for p, q in ((a[k], b[k]), (b[k], c[k]), (c[k], a[k])):
            edge = (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])
            inside &= np.sign(area[k]) * edge >= 0
        canvas[lo[k, 1]:hi[k, 1] + 1, lo[k, 0]:hi[k, 0] + 1] |= inside
    return canvas


def iou(a, b):
    union = np.logical_or(a, b).sum()
    return np.logical_and(a, b).sum() / union if union else 1.0


def read_obj(path):
    vertices, faces = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            vertices.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.array(vertices), np.array(faces, dtype=np.int64)


def find_object(rec, instance_id):
    return next(o for o in rec["objects"] if o["instance_id"] == instance_id)


# ---------------------------------------------------------------------------------------------
# COCO


def test_coco_loads_in_pycocotools_and_masks_match(dataset):
    coco = COCO(str(dataset / "coco.json"))
    recs = {r["image_id"]: r for r in records(dataset)}
    assert sorted(coco.getImgIds()) == sorted(recs)
    n_objects = sum(len(r["objects"]) for r in recs.values())
    assert 0 < len(coco.getAnnIds()) <= n_objects
    cats = coco.loadCats(coco.getCatIds())
    assert [c["name"] for c in cats] == ["chair"] and cats[0]["id"] == 1
    for cat in cats:
        assert len(cat["keypoints"]) == 8
        assert len(cat["skeleton"]) == 12
        # 1-based pairs of corners that differ in exactly one bit.
        for a, b in cat["skeleton"]:
            assert 1 <= a <= 8 and 1 <= b <= 8 and bin((a - 1) ^ (b - 1)).count("1") == 1
    for ann in coco.loadAnns(coco.getAnnIds()):
        rec = recs[ann["image_id"]]
        obj = find_object(rec, ann["instance_id"])
        mask = read_png(dataset / rec["mask"]) == obj["instance_id"]
        np.testing.assert_array_equal(coco.annToMask(ann).astype(bool), mask)
        assert ann["area"] == mask.sum() == obj["px_count_visib"]
        np.testing.assert_allclose(ann["bbox"], mask_api.toBbox(ann["segmentation"]))
        x0, y0, x1, y1 = obj["bbox_visible"]
        assert ann["bbox"] == [x0, y0, x1 - x0, y1 - y0]
        assert ann["segmentation"]["size"] == [rec["height"], rec["width"]]
        assert ann["f_px"] == rec["f_px"] and ann["K"] == rec["K"]
        assert ann["R"] == obj["R"] and ann["t"] == obj["t"] and ann["dims"] == obj["dims"]


def test_coco_keypoints_are_the_corners_under_the_half_pixel_convention(dataset):
    coco = json.loads((dataset / "coco.json").read_text())
    recs = {r["image_id"]: r for r in records(dataset)}
    for ann in coco["annotations"]:
        rec = recs[ann["image_id"]]
        obj = find_object(rec, ann["instance_id"])
        kp = np.array(ann["keypoints"], dtype=np.float64).reshape(8, 3)
        corners = np.array(obj["box_corners_2d"])
        inside = (corners[:, 0] >= 0) & (corners[:, 1] >= 0) \
            & (corners[:, 0] < rec["width"]) & (corners[:, 1] < rec["height"])
        np.testing.assert_array_equal(kp[:, 2] > 0, inside)
        # detectron2 adds 0.5 on load: the loaded keypoints are synth's continuous corners.
        np.testing.assert_allclose(kp[inside, :2] + 0.5, corners[inside], atol=1e-9)
        assert np.all(kp[~inside] == 0)
        assert ann["num_keypoints"] == inside.sum()
        # Visibility 1 exactly when the surface at the corner's pixel is nearer than the corner.
        mask = read_png(dataset / rec["mask"])
        depth = read_exr(dataset / rec["depth"])["Y"]
        R, t = np.array(obj["R"]), np.array(obj["t"])
        z = (np.array(obj["box_corners_3d"]) @ R.T + t)[:, 2]
        for k in np.flatnonzero(inside):
            col, row = int(np.floor(corners[k, 0])), int(np.floor(corners[k, 1]))
            nearer = 0 < depth[row, col] < z[k] - HIDDEN_CORNER_TOLERANCE_M
            assert kp[k, 2] == (1 if mask[row, col] > 0 and nearer else 2)


# ---------------------------------------------------------------------------------------------
# Pix3D

PIX3D_KEYS = {"img", "category", "img_size", "2d_keypoints", "mask", "img_source", "model",
              "model_raw", "model_source", "3d_keypoints", "voxel", "rot_mat", "trans_mat",
              "focal_length", "cam_position", "inplane_rotation", "truncated", "occluded",
              "slightly_occluded", "bbox"}


def meshrcnn_project(points, R, t, focal_length, w, h):
    """Mesh R-CNN's Pix3D projection (meshrcnn issue #8): camera +x left, +y up."""
    f = focal_length * w / 32
    xc = points @ R.T + t
    assert np.all(xc[:, 2] > 0)
    return np.stack([-f * xc[:, 0] / xc[:, 2] + w / 2, -f * xc[:, 1] / xc[:, 2] + h / 2], -1)


def test_pix3d_models_projected_with_meshrcnns_formula_reproduce_the_masks(dataset):
    entries = json.loads((dataset / "pix3d.json").read_text())
    recs = {r["rgb"]: r for r in records(dataset)}
    assert entries
    for e in entries:
        assert PIX3D_KEYS <= set(e)
        assert all(isinstance(e[k], bool) for k in ("truncated", "occluded", "slightly_occluded"))
        rec = recs[e["img"]]
        w, h = e["img_size"]
        assert (w, h) == (rec["width"], rec["height"])
        assert e["focal_length"] == pytest.approx(rec["f_px"] * 32 / w, rel=1e-12)
        R, t = np.array(e["rot_mat"]), np.array(e["trans_mat"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        vertices, faces = read_obj(dataset / e["model"])
        silhouette = rasterise(meshrcnn_project(vertices, R, t, e["focal_length"], w, h), faces, w, h)
        mask_png = read_png(dataset / e["mask"])
        assert mask_png.dtype == np.uint8 and set(np.unique(mask_png)) <= {0, 255}
        mask = mask_png == 255
        instance_id = int(re.search(r"_(\d+)\.png$", e["mask"]).group(1))
        np.testing.assert_array_equal(mask, read_png(dataset / rec["mask"]) == instance_id)
        if len(rec["objects"]) == 1:
            assert iou(silhouette, mask) > MIN_MASK_IOU, e["mask"]
        x0, y0, x1, y1 = find_object(rec, instance_id)["bbox_visible"]
        assert e["bbox"] == [x0, y0, x1, y1]
        # The 3D keypoints (box corners, model frame) project onto the 2D keypoints.
        corners = np.loadtxt(dataset / e["3d_keypoints"])
        kp = meshrcnn_project(corners, R, t, e["focal_length"], w, h)
        np.testing.assert_allclose(kp, np.array(e["2d_keypoints"][0]), atol=1e-6)
        # cam_position is the camera centre in the model frame.
        np.testing.assert_allclose(R @ np.array(e["cam_position"]) + t, 0, atol=1e-9)


def test_meshrcnn_file_loads_in_pycocotools(dataset):
    coco = COCO(str(dataset / "pix3d_meshrcnn.json"))
    pix3d = json.loads((dataset / "pix3d.json").read_text())
    anns = coco.loadAnns(coco.getAnnIds())
    assert len(anns) == len(pix3d)
    for ann, e in zip(anns, pix3d):
        img = coco.loadImgs(ann["image_id"])[0]
        assert ann["K"] == [pytest.approx(e["focal_length"] * img["width"] / 32),
                            img["width"] / 2, img["height"] / 2]
        assert (dataset / ann["segmentation"]).is_file() and (dataset / ann["model"]).is_file()
        assert ann["rot_mat"] == e["rot_mat"] and ann["trans_mat"] == e["trans_mat"]


# ---------------------------------------------------------------------------------------------
# BOP


def load_json_int_keys(path):
    """bop_toolkit's inout.load_json(keys_to_int=True), insisting that every top-level key is
    an integer written as a string."""
    with open(path) as f:
        content = json.load(f)
    for k in content:
        assert isinstance(k, str) and k.lstrip("-").isdigit(), f"{path}: key {k!r}"
    return {int(k): v for k, v in content.items()}


def load_json(path):
    with open(path) as f:
        return json.load(f)


PLY_TYPES = {"float": "<f4", "double": "<f8", "int": "<i4", "uchar": "u1"}


def read_ply(path):
    """Binary little-endian PLY limited to the property types bop_toolkit's load_ply reads."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    n_vertices = n_faces = 0
    props, section = [], None
    for line in header:
        words = line.split()
        if words[:2] == ["element", "vertex"]:
            n_vertices, section = int(words[2]), "vertex"
        elif words[:2] == ["element", "face"]:
            n_faces, section = int(words[2]), "face"
        elif words[0] == "property" and section == "vertex":
            assert words[1] in PLY_TYPES
            props.append((words[2], PLY_TYPES[words[1]]))
        elif words[0] == "property" and section == "face":
            assert words[1:] == ["list", "uchar", "int", "vertex_indices"]
    vertices = np.frombuffer(data, dtype=np.dtype(props), count=n_vertices, offset=end)
    face_dtype = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    faces = np.frombuffer(data, dtype=face_dtype, count=n_faces, offset=end + vertices.nbytes)
    assert np.all(faces["n"] == 3)
    assert end + vertices.nbytes + faces.nbytes == len(data)
    pts = np.stack([vertices["x"], vertices["y"], vertices["z"]], -1).astype(np.float64)
    return pts, faces["i"].astype(np.int64)


def calc_2d_bbox(mask):
    """bop_toolkit misc.calc_2d_bbox over a mask's pixels: [x, y, max - min, max - min]."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def test_bop_models_are_millimetre_ply_with_their_info(dataset):
    bop = dataset / "bop"
    camera = load_json(bop / "camera.json")
    assert {"cx", "cy", "depth_scale", "fx", "fy", "height", "width"} <= set(camera)
    models_info = load_json_int_keys(bop / "models" / "models_info.json")
    obj_ids = load_json_int_keys(bop / "obj_ids.json")
    manifest = {m["id"]: m for m in load_json(dataset / "manifest.json")["models"]}
    assert sorted(models_info) == sorted(obj_ids) == list(range(1, len(obj_ids) + 1))
    for obj_id, info in models_info.items():
        pts, _ = read_ply(bop / "models" / f"obj_{obj_id:06d}.ply")
        np.testing.assert_allclose([info["min_x"], info["min_y"], info["min_z"]], pts.min(0), atol=1e-3)
        np.testing.assert_allclose([info["size_x"], info["size_y"], info["size_z"]],
                                   np.ptp(pts, 0), atol=1e-3)
        unique = np.unique(pts, axis=0)
        d = max(np.sqrt(((unique[i:i + 512, None] - unique[None]) ** 2).sum(-1)).max()
                for i in range(0, len(unique), 512))
        assert info["diameter"] == pytest.approx(d, rel=1e-6)
        dims_mm = np.array(manifest[obj_ids[obj_id]["model"]]["dims"]) * 1000
        np.testing.assert_allclose(np.ptp(pts, 0), dims_mm, rtol=1e-4)


def test_bop_scenes_follow_the_rules_and_models_reproduce_the_masks(dataset):
    bop = dataset / "bop"
    recs = {r["image_id"]: r for r in records(dataset)}
    obj_ids = load_json_int_keys(bop / "obj_ids.json")
    models = {i: read_ply(bop / "models" / f"obj_{i:06d}.ply") for i in obj_ids}
    scenes = sorted(p for p in (bop / "train").iterdir() if p.is_dir())
    assert [p.name for p in scenes] == ["000000"]
    scene = scenes[0]
    cams = load_json_int_keys(scene / "scene_camera.json")
    gts = load_json_int_keys(scene / "scene_gt.json")
    infos = load_json_int_keys(scene / "scene_gt_info.json")
    assert sorted(cams) == sorted(gts) == sorted(infos) == sorted(recs)
    for im_id, rec in recs.items():
        K = np.array(cams[im_id]["cam_K"]).reshape(3, 3)
        np.testing.assert_allclose(K, rec["K"])
        depth_png = read_png(scene / "depth" / f"{im_id:06d}.png")
        assert depth_png.dtype == np.uint16
        scale = cams[im_id]["depth_scale"]
        depth_exr_mm = read_exr(dataset / rec["depth"])["Y"] * 1000.0
        assert np.abs(depth_png * scale - depth_exr_mm).max() <= scale / 2 + 1e-3
        rgb = read_png(scene / "rgb" / f"{im_id:06d}.png")
        assert rgb.shape == (rec["height"], rec["width"], 3)
        ids = read_png(dataset / rec["mask"])
        assert len(gts[im_id]) == len(infos[im_id]) == len(rec["objects"])
        for gt_id, (gt, info, obj) in enumerate(zip(gts[im_id], infos[im_id], rec["objects"])):
            R = np.array(gt["cam_R_m2c"]).reshape(3, 3)
            t = np.array(gt["cam_t_m2c"])
            np.testing.assert_allclose(R, obj["R"], atol=1e-12)
            np.testing.assert_allclose(t, np.array(obj["t"]) * 1000.0, rtol=1e-12)
            assert obj_ids[gt["obj_id"]]["model"] == obj["model"]["id"]
            name = f"{im_id:06d}_{gt_id:06d}.png"
            visib, full = read_png(scene / "mask_visib" / name), read_png(scene / "mask" / name)
            for m in (visib, full):
                assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
            visib, full = visib == 255, full == 255
            np.testing.assert_array_equal(visib, ids == obj["instance_id"])
            assert np.all(full[visib])
            # Projecting the model with cam_K, cam_R_m2c, cam_t_m2c reproduces the masks.
            pts, faces = models[gt["obj_id"]]
            uvw = (pts @ R.T + t) @ K.T
            silhouette = rasterise(uvw[:, :2] / uvw[:, 2:], faces, rec["width"], rec["height"])
            assert iou(silhouette, full) > MIN_MASK_IOU
            if len(rec["objects"]) == 1:
                assert iou(silhouette, visib) > MIN_MASK_IOU
            assert info["px_count_visib"] == visib.sum()
            assert info["px_count_valid"] == np.logical_and(full, depth_png > 0).sum()
            assert info["px_count_all"] >= full.sum()
            assert info["bbox_visib"] == calc_2d_bbox(visib)
            assert info["visib_fract"] == pytest.approx(info["px_count_visib"] / info["px_count_all"])
            if not obj["truncated"]:
                assert info["bbox_obj"] == calc_2d_bbox(full)
                assert info["px_count_all"] == full.sum()


# ---------------------------------------------------------------------------------------------
# NOCS


def test_nocs_coordinates_masks_and_meta_read_as_nocs_does(dataset):
    nocs = dataset / "nocs" / "train"
    for rec in records(dataset):
        i = rec["image_id"]
        stem = f"{nocs}/{i // 10:05d}/{i % 10:04d}"
        assert os.path.isfile(f"{stem}_color.png")
        # NOCSDataset.load_mask: imread(mask)[:, :, 2]; imread(coord)[:, :, (2, 1, 0)] / 255;
        # process_data then flips z.
        mask = cv2.imread(f"{stem}_mask.png")[:, :, 2]
        coord = cv2.imread(f"{stem}_coord.png")[:, :, :3][:, :, (2, 1, 0)].astype(np.float32) / 255
        coord[:, :, 2] = 1 - coord[:, :, 2]
        ids = read_png(dataset / rec["mask"])
        np.testing.assert_array_equal(mask == 255, ids == 0)
        assert sorted(np.unique(mask))[-1] == 255
        lf = read_exr(dataset / rec["lf"])
        xyz = np.stack([lf["R"], lf["G"], lf["B"]], -1)
        for obj in rec["objects"]:
            sel = mask == obj["instance_id"]
            np.testing.assert_array_equal(sel, ids == obj["instance_id"])
            expected = xyz[sel] / np.linalg.norm(obj["dims"]) + 0.5
            assert np.abs(coord[sel] - expected).max() <= 0.5 / 255 + 1e-6
        with open(f"{stem}_meta.txt") as f:
            lines = [line[:-1].split(" ") for line in f]
        assert [(int(w[0]), int(w[1])) for w in lines] == \
            [(o["instance_id"], 1) for o in rec["objects"]]
        depth = read_png(f"{stem}_depth.png")
        assert depth.dtype == np.uint16


def test_preview_writes_a_contact_sheet(synth, dataset, tmp_path):
    out = tmp_path / "sheet.png"
    synth("preview", dataset, "--n", "4", "--out", out, "--quiet")
    sheet = read_png(out)
    width = records(dataset)[0]["width"]
    assert sheet.ndim == 3 and sheet.shape[1] > 2 * min(width, 256)
