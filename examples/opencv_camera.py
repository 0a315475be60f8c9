"""Using a synth sample's full camera with OpenCV.

    synth generate --scene scenes/phone.toml --n 10 --out data/phone
    python examples/opencv_camera.py data/phone 0

Each annotation carries `K` (`[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`) and, for a lens with
distortion, `distortion = {"model": "standard" | "fisheye", "coefficients": [...]}` in
OpenCV's conventions (docs/cameras.md); `synth.dataset.camera(record)` returns them as
OpenCV takes them. This script projects each object's 3D box through the
camera with `cv2.projectPoints` / `cv2.fisheye.projectPoints` (they equal `box_corners_2d`),
draws it, and writes the image undistorted to a pinhole camera with the same `K`
(`cv2.undistort` / `cv2.fisheye.undistortImage`), next to the original.
"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np

try:
    from synth.dataset import camera
except ImportError:
    # The reader is plain Python: without the package installed, read it from the source tree.
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    from synth.dataset import camera


def project(record, points_in_object, R, t):
    K, model, D = camera(record)
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    tvec = np.asarray(t, dtype=np.float64).reshape(3, 1)
    X = np.asarray(points_in_object, dtype=np.float64).reshape(-1, 1, 3)
    if model == "fisheye":
        uv, _ = cv2.fisheye.projectPoints(X, rvec, tvec, K, D.reshape(4, 1), alpha=K[0, 1] / K[0, 0])
    else:
        uv, _ = cv2.projectPoints(X, rvec, tvec, K, D if len(D) else np.zeros(5))
    return uv.reshape(-1, 2)


def undistorted_image(record, image):
    K, model, D = camera(record)
    if model == "pinhole":
        return image.copy()
    if model == "fisheye":
        return cv2.fisheye.undistortImage(image, K, D.reshape(4, 1), Knew=K)
    return cv2.undistort(image, K, D)


def main(root, index):
    root = Path(root)
    lines = (root / "annotations.jsonl").read_text().splitlines()
    record = json.loads(lines[index])
    image = cv2.imread(str(root / record["rgb"]), cv2.IMREAD_COLOR)
    for obj in record["objects"]:
        uv = project(record, obj["box_corners_3d"], obj["R"], obj["t"])
        error = np.abs(uv - np.asarray(obj["box_corners_2d"])).max()
        print(f"object {obj['instance_id']}: OpenCV's corners differ from box_corners_2d by {error:.2e} px")
        for a, b in [(0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4), (0, 4), (1, 5), (2, 6), (3, 7)]:
            cv2.line(image, tuple(np.round(uv[a]).astype(int)), tuple(np.round(uv[b]).astype(int)), (0, 255, 0), 1)
    out = root / f"opencv_{index:06d}.png"
    cv2.imwrite(str(out), np.hstack([image, undistorted_image(record, image)]))
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 0)
