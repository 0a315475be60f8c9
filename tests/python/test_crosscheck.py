"""Cross-checks of `synth solve` and `synth eval` against independent implementations.

EPnP against OpenCV's `cv2.solvePnP(..., flags=cv2.SOLVEPNP_EPNP)`, the fixed-focal refinement
against `cv2.solvePnPRefineLM`, the joint pose and focal refinement (squared loss, Cauchy per
coordinate, Cauchy on the residual norm) against `scipy.optimize.least_squares` on the same data
from the same start, and the metrics of `synth eval` against numpy and scipy's rotations.

Needs: pip install opencv-python-headless scipy numpy pytest
The synth binary: $SYNTH_BIN, else the newer of target/release/synth and target/debug/synth.
"""

import json
import os
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT = 640, 480


def synth_bin():
    env = os.environ.get("SYNTH_BIN")
    if env:
        return env
    candidates = [REPO / "target" / kind / "synth" for kind in ("release", "debug")]
    existing = [c for c in candidates if c.exists()]
    if not existing:
        pytest.fail("no synth binary: build with `cargo build` or set SYNTH_BIN")
    return str(max(existing, key=lambda c: c.stat().st_mtime))


def run_synth(*args):
    result = subprocess.run([synth_bin(), *map(str, args)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return result


def scene(rng, n, noise_px=0.0, outlier_fraction=0.0):
    """A random box-shaped object seen by a centred camera: returns K, R, t, X (n x 3), x (n x 2).
    Outliers are moved 20 to 50 px in a random direction: gross against the 2-3 px loss scales,
    yet leaving EPnP a start from which both optimisers reach the same minimum."""
    f = rng.uniform(0.8, 2.5) * WIDTH
    K = np.array([[f, 0, WIDTH / 2], [0, f, HEIGHT / 2], [0, 0, 1.0]])
    dims = rng.uniform(0.4, 1.5, 3)
    X = rng.uniform(-0.5, 0.5, (n, 3))
    faces = rng.integers(0, 3, n)
    X[np.arange(n), faces] = np.where(rng.random(n) < 0.5, -0.5, 0.5)
    X *= dims
    R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    depth = f * np.linalg.norm(dims) / (0.5 * WIDTH)
    t = np.array([rng.uniform(-0.1, 0.1) * depth, rng.uniform(-0.1, 0.1) * depth, depth])
    x = project(K, R, t, X)
    x += noise_px * rng.standard_normal(x.shape)
    k = int(round(outlier_fraction * n))
    direction = rng.uniform(0, 2 * np.pi, k)
    x[:k] += rng.uniform(20, 50, (k, 1)) * np.stack([np.cos(direction), np.sin(direction)], axis=1)
    return K, R, t, X, x


def project(K, R, t, X):
    cam = X @ R.T + t
    return (cam[:, :2] / cam[:, 2:3]) * K[0, 0] + K[:2, 2]


def solve(tmp_path, cases, *flags):
    """Runs `synth solve` on one image per case (points given as [u, v, X, Y, Z])."""
    pred = tmp_path / "pred.jsonl"
    out = tmp_path / "sol.jsonl"
    with pred.open("w") as fh:
        for i, (f_initial, X, x) in enumerate(cases):
            points = np.hstack([x, X]).tolist()
            record = {"image_id": i, "width": WIDTH, "height": HEIGHT, "f_px": float(f_initial),
                      "objects": [{"instance_id": 1, "points": points}]}
            fh.write(json.dumps(record) + "\n")
    run_synth("solve", "--pred", pred, "--out", out, *flags)
    solutions = []
    for line in out.read_text().splitlines():
        obj = json.loads(line)["objects"][0]
        assert obj["solver"]["status"] == "solved", obj["solver"]
        solutions.append((np.array(obj["pose"]["R"]), np.array(obj["pose"]["t"]), obj["f_px"]))
    return solutions


def angle(Ra, Rb):
    return Rotation.from_matrix(Ra.T @ Rb).magnitude()


def opencv_epnp(K, X, x):
    ok, rvec, tvec = cv2.solvePnP(X, x, K, None, flags=cv2.SOLVEPNP_EPNP)
    assert ok
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


def test_epnp_matches_opencv_without_noise(tmp_path):
    """Noise-free: both are exact, so they agree to 1e-6 (rotation in rad, translation relative)."""
    rng = np.random.default_rng(1)
    cases, truth = [], []
    for _ in range(10):
        K, R, t, X, x = scene(rng, 60)
        cases.append((K[0, 0], X, x))
        truth.append((K, R, t))
    for (R_s, t_s, f_s), (K, R, t), (_, X, x) in zip(solve(tmp_path, cases, "--no-refine"), truth, cases):
        R_cv, t_cv = opencv_epnp(K, X, x)
        assert f_s == pytest.approx(K[0, 0], rel=1e-12)
        assert angle(R_s, R_cv) < 1e-6
        assert np.linalg.norm(t_s - t_cv) < 1e-6 * np.linalg.norm(t)
        assert angle(R_s, R) < 1e-9


def test_epnp_matches_opencv_with_noise(tmp_path):
    """1 px noise, 100 points: the two EPnP implementations differ in their beta approximations
    and Gauss-Newton, so they agree to 0.5 degrees and 1% in translation, and neither is further
    than 2 degrees from the truth."""
    rng = np.random.default_rng(2)
    cases, truth = [], []
    for _ in range(10):
        K, R, t, X, x = scene(rng, 100, noise_px=1.0)
        cases.append((K[0, 0], X, x))
        truth.append((K, R, t))
    for (R_s, t_s, _), (K, R, t), (_, X, x) in zip(solve(tmp_path, cases, "--no-refine"), truth, cases):
        R_cv, t_cv = opencv_epnp(K, X, x)
        assert np.degrees(angle(R_s, R_cv)) < 0.5
        assert np.linalg.norm(t_s - t_cv) < 0.01 * np.linalg.norm(t)
        assert np.degrees(angle(R_s, R)) < 2.0


def test_fixed_focal_refinement_matches_opencv_refine_lm(tmp_path):
    """6-DoF least squares with the focal length held: the same minimum as cv2.solvePnPRefineLM
    (1e-6 rad, 1e-6 relative translation)."""
    rng = np.random.default_rng(3)
    cases, truth = [], []
    for _ in range(10):
        K, R, t, X, x = scene(rng, 100, noise_px=1.0)
        cases.append((K[0, 0], X, x))
        truth.append(K)
    for (R_s, t_s, f_s), K, (_, X, x) in zip(solve(tmp_path, cases, "--fixed-focal"), truth, cases):
        R0, t0 = opencv_epnp(K, X, x)
        rvec, tvec = cv2.solvePnPRefineLM(
            X, x, K, None, cv2.Rodrigues(R0)[0], t0.reshape(3, 1),
            criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-14))
        R_cv, t_cv = cv2.Rodrigues(rvec)[0], tvec.ravel()
        assert f_s == pytest.approx(K[0, 0], rel=1e-12)
        assert angle(R_s, R_cv) < 1e-6
        assert np.linalg.norm(t_s - t_cv) < 1e-6 * np.linalg.norm(t_cv)


def scipy_refine(K, X, x, R0, t0, f0, loss, f_scale=1.0, norm_residuals=False):
    """The 7-parameter problem (rotation vector, t, log f) solved by scipy from (R0, t0, f0).

    Per-coordinate losses use scipy's own `loss=`. The norm form (rho of each residual's squared
    norm) is posed as plain least squares on the residuals `e_i sqrt(rho(|e_i|^2) / |e_i|^2)`,
    whose squared norms are exactly `rho(|e_i|^2)`: smooth, so MINPACK's LM converges tightly."""
    c = K[:2, 2]
    s2 = f_scale * f_scale

    def residuals(p):
        R = Rotation.from_rotvec(p[:3]).as_matrix()
        cam = X @ R.T + p[3:6]
        r = cam[:, :2] / cam[:, 2:3] * np.exp(p[6]) + c - x
        if not norm_residuals:
            return r.ravel()
        z = np.sum(r * r, axis=1)
        safe = np.maximum(z, 1e-300)
        factor = np.where(z > 1e-300, np.sqrt(s2 * np.log1p(safe / s2) / safe), 1.0)
        return (r * factor[:, None]).ravel()

    p0 = np.concatenate([Rotation.from_matrix(R0).as_rotvec(), t0, [np.log(f0)]])
    if norm_residuals:
        assert loss == "cauchy"
        loss, method = "linear", "lm"
    else:
        method = "lm" if loss == "linear" else "trf"
    sol = least_squares(residuals, p0, jac="3-point", method=method, loss=loss, f_scale=f_scale,
                        x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000)
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:6], float(np.exp(sol.x[6]))


def robust_cost(K, X, x, R, t, f, loss, f_scale, norm_residuals):
    """synth's cost (1/N) sum rho(z), z the squared residual norm or each squared coordinate."""
    Kf = K.copy()
    Kf[0, 0] = Kf[1, 1] = f
    e = project(Kf, R, t, X) - x
    z = np.sum(e * e, axis=1) if norm_residuals else (e * e).ravel()
    s2 = f_scale * f_scale
    if loss == "linear":
        rho = z
    elif loss == "cauchy":
        rho = s2 * np.log1p(z / s2)
    else:
        rho = np.where(z <= s2, z, 2 * f_scale * np.sqrt(z) - s2)
    return rho.sum() / len(X)


@pytest.mark.parametrize(
    "flags, loss, f_scale, norm_residuals, tolerance",
    [
        ((), "linear", 1.0, False, 1e-6),
        (("--loss", "cauchy", "--loss-scale-px", "2", "--robust-form", "coordinate"),
         "cauchy", 2.0, False, 1e-6),
        (("--loss", "huber", "--loss-scale-px", "3", "--robust-form", "coordinate"),
         "huber", 3.0, False, 1e-6),
        (("--loss", "cauchy", "--loss-scale-px", "2", "--robust-form", "norm"),
         "cauchy", 2.0, True, 3e-5),
    ],
    ids=["squared", "cauchy-coordinate", "huber-coordinate", "cauchy-norm"],
)
def test_joint_refinement_matches_scipy(tmp_path, flags, loss, f_scale, norm_residuals, tolerance):
    """Same data (1 px noise; 10% of the points moved 20-50 px for the robust losses), same start
    (synth's own EPnP pose at the initial focal length, 15% off): synth's LM and scipy's
    least_squares reach the same minimum, to `tolerance` in rotation (rad), translation and focal
    length (relative), and synth's cost is never above scipy's (1e-9 relative).

    For the norm form the minimum lies in a flatter valley along the focal length / depth
    direction, and scipy's LM stops up to ~1e-5 short of it (its cost is then the higher one),
    hence 3e-5 there."""
    outliers = 0.0 if loss == "linear" else 0.1
    rng = np.random.default_rng(4)
    cases, truth = [], []
    for _ in range(8):
        K, R, t, X, x = scene(rng, 200, noise_px=1.0, outlier_fraction=outliers)
        cases.append((1.15 * K[0, 0], X, x))
        truth.append(K)
    (tmp_path / "start").mkdir()
    starts = solve(tmp_path / "start", cases, "--no-refine")
    refined = solve(tmp_path, cases, *flags)
    for (R_s, t_s, f_s), (R0, t0, f0), K, (_, X, x) in zip(refined, starts, truth, cases):
        R_py, t_py, f_py = scipy_refine(K, X, x, R0, t0, f0, loss, f_scale, norm_residuals)
        assert angle(R_s, R_py) < tolerance
        assert np.linalg.norm(t_s - t_py) < tolerance * np.linalg.norm(t_py)
        assert f_s == pytest.approx(f_py, rel=tolerance)
        cost_synth = robust_cost(K, X, x, R_s, t_s, f_s, loss, f_scale, norm_residuals)
        cost_scipy = robust_cost(K, X, x, R_py, t_py, f_py, loss, f_scale, norm_residuals)
        assert cost_synth <= cost_scipy * (1 + 1e-9)
        # And the refinement helped: the focal length is closer than the 15% start.
        assert abs(f_s - K[0, 0]) < 0.15 * K[0, 0]


# The conventions block of a manifest, as synth writes it (synth eval reads the manifest's
# model list and its occlusion threshold).
CONVENTIONS = {
    "camera_axes": "OpenCV: x right, y down, z forward; X_cam = R X_obj + t",
    "object_frame": "origin at the 3D box centre; +y up; front towards +z; +x = y cross z",
    "units": "metres; angles in radians; focal length in pixels (f_px) and mm (f_mm)",
    "pixel_coordinates": "continuous; pixel (i, j) covers [i, i+1) x [j, j+1), centre (i + 0.5, j + 0.5); boxes [x_min, y_min, x_max, y_max]",
    "corner_order": "corner k = (sx dx/2, sy dy/2, sz dz/2), sx = +1 if k&1 else -1, sy = +1 if k&2 else -1, sz = +1 if k&4 else -1",
    "vector19": "(u0, v0, ..., u7, v7) in pixels, then (dx, dy, dz) in metres",
    "sensor_width_mm": 32.0,
    "location_field": "float32 EXR, channels R, G, B = object X, Y, Z (metres) of the surface seen at the pixel centre; 0 on the background",
    "depth": "float32 EXR, channel Y = camera z (metres), not the ray length; 0 on the background",
    "mask": "PNG, 0 = background, k = instance_id k (8-bit; 16-bit past 255 objects)",
    "occluded": "visib_fract < 0.9",
    "truncated": "the amodal box leaves [0, width] x [0, height]"
}


def write_manifest(root, gt_lines):
    """A manifest listing every model the ground-truth lines use, at models/<id>.obj."""
    ids = sorted({o["model"]["id"]: o["category"] for l in gt_lines for o in l["objects"]}.items())
    manifest = {
        "generator": "synth", "synth_version": "0.1.0", "format_version": 1, "complete": True,
        "seed": 0, "n": len(gt_lines), "adapter": "none", "exr_compression": "rle", "scene": {},
        "conventions": CONVENTIONS,
        "models": [{"id": i, "source": "test", "category": c, "variant": "test", "triangles": 1,
                    "dims": [1.0, 1.0, 1.0], "file": f"models/{i}.obj", "pool_index": 0}
                   for i, c in ids],
    }
    (root / "manifest.json").write_text(json.dumps(manifest))


def test_eval_metrics_match_numpy(tmp_path):
    """`synth eval` on hand-written ground truth and predictions: every per-object error equals
    the paper's formula computed here with numpy and scipy (1e-9 relative)."""
    rng = np.random.default_rng(5)
    root = tmp_path / "gt"
    (root / "models").mkdir(parents=True)
    gt_lines, pred_lines, expected = [], [], []
    for i in range(6):
        K, R, t, _, _ = scene(rng, 8)
        dims = rng.uniform(0.4, 1.5, 3)
        corners = np.array([[(1 if k & 1 else -1) * dims[0] / 2, (1 if k & 2 else -1) * dims[1] / 2,
                             (1 if k & 4 else -1) * dims[2] / 2] for k in range(8)])
        model = np.vstack([corners, rng.uniform(-0.5, 0.5, (20, 3)) * dims])
        model_id = f"chair-{i:04d}"
        (root / "models" / f"{model_id}.obj").write_text(
            "".join(f"v {a} {b} {c}\n" for a, b, c in model))
        uv = project(K, R, t, corners)
        box = [float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max())]
        gt_lines.append({
            "image_id": i, "rgb": f"rgb/{i:06d}.png", "lf": f"lf/{i:06d}.exr",
            "mask": f"mask/{i:06d}.png", "depth": f"depth/{i:06d}.exr", "width": WIDTH, "height": HEIGHT,
            "f_px": K[0, 0], "f_mm": K[0, 0] * 32 / WIDTH, "K": K.tolist(), "seed": i,
            "objects": [{
                "instance_id": 1, "category": "chair", "model": {"id": model_id, "source": "test"},
                "R": R.tolist(), "t": t.tolist(), "dims": dims.tolist(), "box_corners_3d": corners.tolist(),
                "box_corners_2d": uv.tolist(), "vector19": uv.ravel().tolist() + dims.tolist(),
                "bbox_visible": box, "bbox_amodal": box, "px_count_all": 100, "px_count_visib": 100,
                "visib_fract": 1.0, "truncated": False, "occluded": False}]})
        R_p = R @ Rotation.from_rotvec(rng.normal(0, 0.1, 3)).as_matrix()
        t_p = t * rng.uniform(0.8, 1.2) + rng.normal(0, 0.05, 3)
        f_p = K[0, 0] * rng.uniform(0.8, 1.2)
        box_p = [box[0] + 5, box[1] - 3, box[2] + 8, box[3] + 2]
        pred_lines.append({"image_id": i, "width": WIDTH, "height": HEIGHT, "f_px": f_p,
                           "objects": [{"instance_id": 1, "bbox": box_p,
                                        "pose": {"R": R_p.tolist(), "t": t_p.tolist()}}]})
        K_p = K.copy()
        K_p[0, 0] = K_p[1, 1] = f_p
        d_bbox = np.hypot(box[2] - box[0], box[3] - box[1])
        d_img = np.hypot(WIDTH, HEIGHT)
        moved = np.linalg.norm((model @ R.T + t) - (model @ R_p.T + t_p), axis=1)
        inter = max(0, min(box[2], box_p[2]) - max(box[0], box_p[0])) * max(0, min(box[3], box_p[3]) - max(box[1], box_p[1]))
        area = lambda b: (b[2] - b[0]) * (b[3] - b[1])
        expected.append({
            "iou": inter / (area(box) + area(box_p) - inter),
            "rotation_rad": Rotation.from_matrix(R.T @ R_p).magnitude(),
            "translation": np.linalg.norm(t - t_p) / np.linalg.norm(t),
            "pose": np.mean(d_bbox / d_img * moved / np.linalg.norm(t)),
            "focal": abs(K[0, 0] - f_p) / K[0, 0],
            "projection": np.mean(np.linalg.norm(project(K, R, t, model) - project(K_p, R_p, t_p, model), axis=1)) / d_bbox,
        })
    (root / "annotations.jsonl").write_text("".join(json.dumps(l) + "\n" for l in gt_lines))
    write_manifest(root, gt_lines)
    pred = tmp_path / "pred.jsonl"
    pred.write_text("".join(json.dumps(l) + "\n" for l in pred_lines))
    report_path = tmp_path / "eval.json"
    run_synth("eval", "--gt", root, "--pred", pred, "--json", report_path)
    report = json.loads(report_path.read_text())
    assert report["model_fallbacks"] == []
    objects = sorted(report["objects"], key=lambda o: o["image_id"])
    assert len(objects) == len(expected)
    for got, want in zip(objects, expected):
        for key, value in want.items():
            assert got["errors"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    summary = report["table"]["rows"][0]["summary"]
    assert summary["med_err_p"] == pytest.approx(np.median([e["projection"] for e in expected]), rel=1e-9)
    assert summary["med_err_r_deg"] == pytest.approx(np.degrees(np.median([e["rotation_rad"] for e in expected])), rel=1e-9)


def box_corner_scene(rng, noise_px):
    """A chair-sized box (about 0.5 x 0.9 x 0.5 m) seen from a random direction filling 40-70%
    of the image: its 8 corners (the BB correspondences) with Gaussian noise."""
    dims = np.array([0.5, 0.9, 0.5]) * rng.uniform(0.8, 1.25, 3)
    X = np.array([[(1 if k & 1 else -1), (1 if k & 2 else -1), (1 if k & 4 else -1)]
                  for k in range(8)], dtype=float) * dims / 2
    f = rng.uniform(0.8, 2.5) * WIDTH
    K = np.array([[f, 0, WIDTH / 2], [0, f, HEIGHT / 2], [0, 0, 1.0]])
    R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    depth = f * np.linalg.norm(dims) / (rng.uniform(0.4, 0.7) * WIDTH)
    t = np.array([rng.uniform(-0.05, 0.05) * depth, rng.uniform(-0.05, 0.05) * depth, depth])
    x = project(K, R, t, X) + noise_px * rng.standard_normal((8, 2))
    return K, R, t, X, x


def robust_test_set():
    """The fixed test set of the robust-convergence check: 40 box-corner chairs with 1.5 px
    noise and 12 location-field-like objects (200 surface points, 1 px noise, 10% moved 20-50
    px), the initial focal length 15% off (low for even cases, high for odd)."""
    rng = np.random.default_rng(14)
    cases = [box_corner_scene(rng, 1.5) for _ in range(40)]
    cases += [scene(rng, 200, noise_px=1.0, outlier_fraction=0.1) for _ in range(12)]
    return [(K, X, x, (0.85 if i % 2 == 0 else 1.15) * K[0, 0])
            for i, (K, _, _, X, x) in enumerate(cases)]


@pytest.mark.parametrize("form", ["norm", "coordinate"])
def test_cauchy_refinement_converges_and_is_never_above_scipy(tmp_path, form):
    """Cauchy at the default scale (1 px) on the fixed robust test set: every object converges
    (status `solved`, never the iteration cap), and synth's final cost is never above that of
    scipy's least_squares(method='trf') from the same start (1e-9 relative): loss='cauchy' for
    the per-coordinate form, the norm form posed as least squares on `e_i sqrt(rho / |e_i|^2)`."""
    cases = robust_test_set()
    flat = [(f0, X, x) for _, X, x, f0 in cases]
    (tmp_path / "start").mkdir()
    starts = solve(tmp_path / "start", flat, "--no-refine")
    refined = solve(tmp_path, flat, "--loss", "cauchy", "--robust-form", form)
    norm = form == "norm"
    worst = 0.0
    for (R_s, t_s, f_s), (R0, t0, f0), (K, X, x, _) in zip(refined, starts, cases):
        R_py, t_py, f_py = scipy_refine_trf(K, X, x, R0, t0, f0, norm)
        cost_synth = robust_cost(K, X, x, R_s, t_s, f_s, "cauchy", 1.0, norm)
        cost_scipy = robust_cost(K, X, x, R_py, t_py, f_py, "cauchy", 1.0, norm)
        worst = max(worst, cost_synth / cost_scipy - 1)
        assert cost_synth <= cost_scipy * (1 + 1e-9), (cost_synth, cost_scipy, f_s, f_py)
    print(f"cauchy-{form}: synth's cost at most {worst:+.2e} relative to scipy's")


def scipy_refine_trf(K, X, x, R0, t0, f0, norm_residuals):
    """scipy's TRF on the 7-parameter problem from (R0, t0, f0), Cauchy at scale 1 px."""
    c = K[:2, 2]

    def residuals(p):
        R = Rotation.from_rotvec(p[:3]).as_matrix()
        cam = X @ R.T + p[3:6]
        r = cam[:, :2] / cam[:, 2:3] * np.exp(p[6]) + c - x
        if not norm_residuals:
            return r.ravel()
        z = np.sum(r * r, axis=1)
        safe = np.maximum(z, 1e-300)
        factor = np.where(z > 1e-300, np.sqrt(np.log1p(safe) / safe), 1.0)
        return (r * factor[:, None]).ravel()

    p0 = np.concatenate([Rotation.from_matrix(R0).as_rotvec(), t0, [np.log(f0)]])
    loss = "linear" if norm_residuals else "cauchy"
    sol = least_squares(residuals, p0, jac="3-point", method="trf", loss=loss, f_scale=1.0,
                        x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000)
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:6], float(np.exp(sol.x[6]))
