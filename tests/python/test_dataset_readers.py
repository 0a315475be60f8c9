"""synth's dataset read by third-party readers: the OpenEXR package and OpenCV read the location
field and depth as synth documents them, and the values agree with the annotations' geometry."""

import json
import os

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import OpenEXR  # noqa: E402

# Tolerances: reprojection of the location field onto pixel centres (px) and depth (relative).
LF_TOLERANCE_PX = 0.01
DEPTH_TOLERANCE_REL = 1e-5


def read_exr_channels(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: ch.pixels for name, ch in f.channels().items()}


def test_location_field_and_depth_read_back_in_openexr_and_opencv(synth, tmp_path):
    out = tmp_path / "ds"
    synth("generate", "--category", "sofa", "--n", "3", "--size", "120x90", "--out", out, "--quiet")
    records = [json.loads(line) for line in (out / "annotations.jsonl").read_text().splitlines()]
    assert len(records) == 3
    for rec in records:
        lf = read_exr_channels(out / rec["lf"])
        assert sorted(lf) == ["B", "G", "R"]
        assert all(c.dtype == np.float32 and c.shape == (90, 120) for c in lf.values())
        depth = read_exr_channels(out / rec["depth"])
        assert sorted(depth) == ["Y"] and depth["Y"].dtype == np.float32

        # OpenCV reads R, G, B as a BGR float image: identical values, reversed channel order.
        bgr = cv2.imread(str(out / rec["lf"]), cv2.IMREAD_UNCHANGED)
        assert bgr.dtype == np.float32 and bgr.shape == (90, 120, 3)
        np.testing.assert_array_equal(bgr[..., 2], lf["R"])
        np.testing.assert_array_equal(bgr[..., 1], lf["G"])
        np.testing.assert_array_equal(bgr[..., 0], lf["B"])
        d_cv = cv2.imread(str(out / rec["depth"]), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(d_cv, depth["Y"])

        mask = cv2.imread(str(out / rec["mask"]), cv2.IMREAD_UNCHANGED)
        obj = rec["objects"][0]
        fg = mask == obj["instance_id"]
        assert fg.sum() == obj["px_count_visib"] > 0

        xyz = np.stack([lf["R"], lf["G"], lf["B"]], axis=-1)[fg].astype(np.float64)
        R, t, K = np.array(obj["R"]), np.array(obj["t"]), np.array(rec["K"])
        cam = xyz @ R.T + t
        uv = cam @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        rows, cols = np.nonzero(fg)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=-1)
        assert np.abs(uv - centres).max() < LF_TOLERANCE_PX
        rel = np.abs(depth["Y"][fg] - cam[:, 2]) / cam[:, 2]
        assert rel.max() < DEPTH_TOLERANCE_REL
        assert np.all(depth["Y"][~fg] == 0) and np.all(xyz.shape[0] == fg.sum())
