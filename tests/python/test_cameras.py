"""Samples rendered through full cameras (aspect, principal point, skew, OpenCV's standard and
fisheye distortion, crops) checked independently with OpenCV: `cv2.projectPoints` /
`cv2.fisheye.projectPoints` with the annotated `K` and `distortion` reproduce `box_corners_2d`
and put every foreground location-field point on its pixel centre, and OpenCV's iterative
undistortion agrees with the ray synth rendered each pixel with."""

import json
import sys

import cv2
import numpy as np
import OpenEXR
import pytest

from conftest import REPO

try:
    import synth.dataset as reader
except ImportError:
    # The reader is plain Python: without the package, read it from the source tree.
    sys.path.insert(0, str(REPO / "python"))
    import synth.dataset as reader

# Tolerances: box corners (px), location field onto pixel centres (px), and the pixel's
# undistorted normalised ray against OpenCV's inverse (normalised units, f32 storage of the
# location field bounds it).
CORNER_TOLERANCE_PX = 1e-6
LF_TOLERANCE_PX = 0.01
UNDISTORT_TOLERANCE = 1e-5

PRESETS = {"phone": "standard", "crop": None, "action-camera": "fisheye"}


def read_lf(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        channels = {name: ch.pixels for name, ch in f.channels().items()}
    return np.stack([channels["R"], channels["G"], channels["B"]], axis=-1).astype(np.float64)


def read_mask(path):
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def project(record, points_in_object, R, t):
    """OpenCV's projection of object points with the record's camera."""
    K = np.array(record["K"], dtype=np.float64)
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    tvec = np.asarray(t, dtype=np.float64).reshape(3, 1)
    X = np.asarray(points_in_object, dtype=np.float64).reshape(-1, 1, 3)
    distortion = record.get("distortion")
    if distortion is not None and distortion["model"] == "fisheye":
        D = np.asarray(distortion["coefficients"], dtype=np.float64).reshape(4, 1)
        uv, _ = cv2.fisheye.projectPoints(X, rvec, tvec, K, D, alpha=K[0, 1] / K[0, 0])
    else:
        coefficients = [] if distortion is None else distortion["coefficients"]
        D = np.asarray(coefficients or [0.0] * 5, dtype=np.float64)
        uv, _ = cv2.projectPoints(X, rvec, tvec, K, D)
    return uv.reshape(-1, 2)


def undistort(record, pixels):
    """OpenCV's iterative inverse of the record's camera: normalised undistorted points."""
    K = np.array(record["K"], dtype=np.float64)
    distortion = record.get("distortion")
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    if distortion is not None and distortion["model"] == "fisheye":
        D = np.asarray(distortion["coefficients"], dtype=np.float64).reshape(4, 1)
        # cv2.fisheye takes no skew in undistortPoints: remove it from the pixels first.
        skew = K[0, 1]
        v = (pts[..., 1] - K[1, 2]) / K[1, 1]
        straight = pts.copy()
        straight[..., 0] -= skew * v
        K0 = K.copy()
        K0[0, 1] = 0.0
        out = cv2.fisheye.undistortPoints(straight, K0, D, criteria=criteria)
    else:
        coefficients = [] if distortion is None else distortion["coefficients"]
        D = np.asarray(coefficients or [0.0] * 5, dtype=np.float64)
        out = cv2.undistortPointsIter(pts, K, D, None, None, criteria)
    return out.reshape(-1, 2)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_opencv_reproduces_corners_and_location_fields(synth, tmp_path, preset):
    out = tmp_path / preset
    scene = REPO / "scenes" / f"{preset}.toml"
    synth("generate", "--scene", scene, "--n", "3", "--size", "160x120", "--out", out, "--quiet")
    records = [json.loads(line) for line in (out / "annotations.jsonl").read_text().splitlines()]
    assert len(records) == 3
    foreground = 0
    for record in records:
        distortion = record.get("distortion")
        assert (distortion or {}).get("model") == PRESETS[preset], distortion
        # The reader hands the camera over in OpenCV's form.
        camera = reader.camera(record)
        assert camera.model == (PRESETS[preset] or "pinhole"), camera
        assert np.array_equal(camera.K, np.asarray(record["K"])), camera
        assert camera.dist_coeffs.tolist() == (distortion or {}).get("coefficients", []), camera
        for obj in record["objects"]:
            uv = project(record, obj["box_corners_3d"], obj["R"], obj["t"])
            error = np.abs(uv - np.asarray(obj["box_corners_2d"])).max()
            assert error < CORNER_TOLERANCE_PX, f"{preset}: corners differ by {error} px"
        lf = read_lf(out / record["lf"])
        mask = read_mask(out / record["mask"])
        for obj in record["objects"]:
            rows, cols = np.nonzero(mask == obj["instance_id"])
            if len(rows) == 0:
                continue
            foreground += len(rows)
            centres = np.stack([cols + 0.5, rows + 0.5], axis=-1)
            uv = project(record, lf[rows, cols], obj["R"], obj["t"])
            error = np.linalg.norm(uv - centres, axis=-1).max()
            assert error < LF_TOLERANCE_PX, f"{preset}: location field {error} px off"

            # The ray synth rendered each pixel with is the location-field point's direction.
            R = np.asarray(obj["R"], dtype=np.float64)
            X = lf[rows, cols] @ R.T + np.asarray(obj["t"])
            rays = X[:, :2] / X[:, 2:3]
            opencv = undistort(record, centres)
            diff = np.abs(opencv - rays).max()
            assert diff < UNDISTORT_TOLERANCE, f"{preset}: OpenCV's inverse differs by {diff}"
    assert foreground > 500, f"{preset}: only {foreground} foreground pixels"


def test_opencv_example_runs_on_a_fisheye_dataset(synth, tmp_path):
    import re
    import subprocess

    out = tmp_path / "action"
    scene = REPO / "scenes" / "action-camera.toml"
    synth("generate", "--scene", scene, "--n", "2", "--size", "160x120", "--out", out, "--quiet")
    run = subprocess.run(
        [sys.executable, str(REPO / "examples" / "opencv_camera.py"), str(out), "1"],
        capture_output=True, text=True, check=True,
    )
    errors = [float(e) for e in re.findall(r"differ from box_corners_2d by (\S+) px", run.stdout)]
    assert errors and max(errors) < CORNER_TOLERANCE_PX, run.stdout
    assert (out / "opencv_000001.png").is_file(), run.stdout
