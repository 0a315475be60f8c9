"""The Python module (python/, `pip install ./python`): synth.Generator's samples are the CLI's
files decoded, synth.solve / synth.eval give the CLI's JSON, bad input raises the CLI's
messages, and synth.torch.SyntheticDataset splits a run across DataLoader workers like
`--shard`, the same with fork and spawn.

Where the module is not installed, these tests are skipped, unless SYNTH_REQUIRE_PYTHON_MODULE
is set (then that is a failure)."""

import hashlib
import json
import os
import pathlib
import subprocess
import sys

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]

try:
    import synth
    import synth._native  # noqa: F401
    from synth import dataset as reader
except ImportError as e:  # pragma: no cover - depends on the environment
    if os.environ.get("SYNTH_REQUIRE_PYTHON_MODULE"):
        raise
    pytest.skip(f"the synth module is not installed (pip install ./python): {e}",
                allow_module_level=True)


@pytest.fixture
def synth_cli(request):
    """conftest's `synth` fixture (the CLI runner) under a name that leaves `synth`, the module,
    visible in the tests."""
    return request.getfixturevalue("synth")


def cli_error(synth_cli, *args) -> str:
    """The CLI's one-line error for these arguments (exit code 2 checked)."""
    result = synth_cli(*args, check=False)
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("synth: error: "), line
    return line[len("synth: error: "):]


def assert_sample_equals_files(sample, root: pathlib.Path, line: str):
    """`sample` equals the files the CLI wrote for its record `line`, bit for bit."""
    record = json.loads(line)
    assert sample["annotation"] == record
    assert list(sample["annotation"]) == list(record), "same keys in the same order"
    rgb = reader.read_rgb(root / record["rgb"])
    lf = reader.read_location_field(root / record["lf"])
    mask = reader.read_mask(root / record["mask"])
    depth = reader.read_depth(root / record["depth"])
    for name, got, want in [
        ("rgb", sample["rgb"], rgb),
        ("location_field", sample["location_field"], lf),
        ("mask", sample["mask"], mask),
        ("depth", sample["depth"], depth),
    ]:
        assert got.dtype == want.dtype, name
        assert got.shape == want.shape, name
        assert got.tobytes() == want.tobytes(), f"{name} of image {record['image_id']}"
        assert got.flags["C_CONTIGUOUS"], name


CASES = [
    # (CLI flags, Generator keywords, indices asked for, out of order)
    (["--category", "chair", "--size", "64x48", "--seed", "3"],
     dict(category="chair", size=(64, 48), seed=3), [3, 0, 2]),
    (["--category", "car", "--size", "72x40", "--seed", "11"],
     dict(category="car", size="72x40", seed=11), [1, 3]),
    (["--scene", str(REPO / "scenes" / "multi.toml"), "--size", "64x64", "--seed", "5"],
     dict(scene=REPO / "scenes" / "multi.toml", size=(64, 64), seed=5), [2, 0, 1]),
]


@pytest.mark.parametrize("flags,keywords,indices", CASES, ids=["chair", "car", "multi"])
def test_generator_samples_are_the_cli_files_decoded(synth_cli, tmp_path, flags, keywords, indices):
    root = tmp_path / "ds"
    synth_cli("generate", *flags, "--n", "4", "--out", root, "--quiet")
    lines = (root / "annotations.jsonl").read_text().splitlines()
    gen = synth_module_generator(keywords)
    for i in indices:
        assert_sample_equals_files(gen.sample(i), root, lines[i])
    manifest = json.loads((root / "manifest.json").read_text())
    assert gen.draw_key == manifest["draw_key"]
    assert gen.adapter == manifest["adapter"]
    if "multi" in str(keywords.get("scene", "")):
        counts = [len(json.loads(line)["objects"]) for line in lines]
        assert max(counts) >= 2, counts
    # A stream of the whole run and of one shard yields the same samples, in order.
    with gen.stream(4) as stream:
        streamed = list(stream)
    assert [s["annotation"]["image_id"] for s in streamed] == [0, 1, 2, 3]
    for s, line in zip(streamed, lines):
        assert_sample_equals_files(s, root, line)
    shard = list(gen.stream(4, (1, 2)))
    assert [s["annotation"]["image_id"] for s in shard] == [2, 3]


def synth_module_generator(keywords):
    return synth.Generator(**keywords)


def test_a_stream_closed_early_stops_and_a_shard_range_is_the_clis(tmp_path):
    gen = synth.Generator(category="table", size=(32, 24), seed=1)
    stream = gen.stream(1000)
    first = next(stream)
    assert first["annotation"]["image_id"] == 0
    stream.close()
    with pytest.raises(StopIteration):
        next(stream)
    # --shard K/N: [n K / N, n (K + 1) / N).
    assert synth.shard_range(10, 0, 3) == (0, 3)
    assert synth.shard_range(10, 2, 3) == (6, 10)
    with pytest.raises(ValueError, match="shard index"):
        synth.shard_range(10, 3, 3)


def projected(R, t, f, c, points):
    cam = points @ R.T + t
    return f * cam[:, :2] / cam[:, 2:3] + c


def correspondences():
    """A chair-sized object seen from 3 m with a 600 px focal length, points with 0.5 px noise
    and three gross outliers."""
    rng = np.random.default_rng(4)
    angle = 0.7
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    t = np.array([0.1, -0.05, 3.0])
    points_3d = rng.uniform(-0.4, 0.4, size=(40, 3))
    points_2d = projected(R, t, 600.0, np.array([320.0, 240.0]), points_3d)
    points_2d += rng.normal(0, 0.5, size=points_2d.shape)
    points_2d[:3] += 40.0
    return points_2d, points_3d


SOLVE_CASES = [
    ([], {}),
    (["--loss", "cauchy", "--ransac"], dict(loss="cauchy", ransac=True)),
    (["--fixed-focal"], dict(fixed_focal=True)),
    (["--loss", "huber", "--loss-scale-px", "2", "--robust-form", "coordinate"],
     dict(loss="huber", loss_scale_px=2.0, robust_form="coordinate")),
]


@pytest.mark.parametrize("flags,keywords", SOLVE_CASES, ids=["squared", "ransac", "fixed", "huber"])
def test_solve_gives_the_clis_solution(synth_cli, tmp_path, flags, keywords):
    points_2d, points_3d = correspondences()
    f_px = 540.0
    record = {
        "image_id": 0,
        "width": 640,
        "height": 480,
        "f_px": f_px,
        "objects": [{"instance_id": 1, "points": np.hstack([points_2d, points_3d]).tolist()}],
    }
    pred = tmp_path / "pred.jsonl"
    pred.write_text(json.dumps(record) + "\n")
    out = tmp_path / "solutions.jsonl"
    synth_cli("solve", "--pred", pred, "--out", out, "--quiet", *flags)
    want = json.loads(out.read_text())["objects"][0]
    got = synth.solve(points_2d, points_3d, f_px=f_px, image_size=(640, 480), **keywords)
    assert got["record"] == want
    assert got["solver"] == want["solver"]
    np.testing.assert_array_equal(got["R"], np.array(want["pose"]["R"]))
    np.testing.assert_array_equal(got["t"], np.array(want["pose"]["t"]))
    assert got["f_px"] == want["f_px"]
    assert got["R"].shape == (3, 3) and got["t"].shape == (3,)
    if keywords.get("fixed_focal"):
        assert got["f_px"] == f_px
    elif keywords.get("loss") or keywords.get("ransac"):
        # A robust loss or RANSAC recovers the focal length from the 540 px guess to within 3%
        # of 600 px despite the three gross outliers; the squared loss is pulled off by them
        # (472 px), and is checked above only against the CLI.
        assert abs(got["f_px"] - 600.0) < 18.0, got["f_px"]


def test_solve_takes_a_19_vector_like_the_cli(synth_cli, tmp_path):
    dims = np.array([0.5, 0.9, 0.6])
    signs = np.array([[1 if k & 1 else -1, 1 if k & 2 else -1, 1 if k & 4 else -1] for k in range(8)])
    corners = signs * dims / 2
    R = np.eye(3)
    t = np.array([0.0, 0.0, 4.0])
    uv = projected(R, t, 800.0, np.array([256.0, 256.0]), corners)
    vector19 = np.concatenate([uv.reshape(-1), dims])
    record = {"image_id": 0, "width": 512, "height": 512, "f_mm": 40.0,
              "objects": [{"instance_id": 1, "vector19": vector19.tolist()}]}
    pred = tmp_path / "pred.jsonl"
    pred.write_text(json.dumps(record) + "\n")
    out = tmp_path / "solutions.jsonl"
    synth_cli("solve", "--pred", pred, "--out", out, "--quiet")
    want = json.loads(out.read_text())["objects"][0]
    got = synth.solve(vector19=vector19, f_mm=40.0, image_size=(512, 512))
    assert got["record"] == want
    np.testing.assert_allclose(got["t"], t, atol=1e-6)
    assert abs(got["f_px"] - 800.0) < 1e-6


def test_eval_gives_the_clis_report(synth_cli, tmp_path):
    root = tmp_path / "ds"
    synth_cli("generate", "--category", "sofa", "--n", "3", "--size", "64x48", "--out", root, "--quiet")
    records = []
    for line in (root / "annotations.jsonl").read_text().splitlines():
        a = json.loads(line)
        objects = []
        for o in a["objects"]:
            R = np.array(o["R"])
            # Predictions a little off the ground truth: 2 degrees about y, 3% in f.
            c, s = np.cos(np.radians(2)), np.sin(np.radians(2))
            off = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
            objects.append({"instance_id": o["instance_id"],
                            "pose": {"R": (off @ R).tolist(), "t": o["t"]}})
        records.append({"image_id": a["image_id"], "width": a["width"], "height": a["height"],
                        "f_px": a["f_px"] * 1.03, "objects": objects})
    pred = tmp_path / "pred.jsonl"
    pred.write_text("".join(json.dumps(r) + "\n" for r in records))
    report = tmp_path / "report.json"
    result = synth_cli("eval", "--gt", root, "--pred", pred, "--json", report, "--quiet")
    assert result.returncode == 0
    want = json.loads(report.read_text())
    assert synth.eval(root, pred) == want
    from_list = synth.eval(root, records)
    assert from_list["predictions"] == "<list>"
    assert {**from_list, "predictions": want["predictions"]} == want
    assert len(want["objects"]) == 3
    for o in want["objects"]:
        assert abs(o["errors"]["rotation_rad"] - np.radians(2.0)) < 1e-9, o


def test_bad_input_raises_the_clis_messages(synth_cli, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(ValueError) as e:
        synth.Generator(category="chiar")
    assert str(e.value) == cli_error(synth_cli, "generate", "--category", "chiar", "--out", out)
    with pytest.raises(FileNotFoundError) as e:
        synth.Generator(scene=tmp_path / "missing.toml")
    assert str(e.value) == cli_error(synth_cli, "generate", "--scene", tmp_path / "missing.toml",
                                     "--out", out)
    with pytest.raises(ValueError) as e:
        synth.Generator(size=(0, 0))
    assert str(e.value) == cli_error(synth_cli, "generate", "--size", "0x0", "--out", out)
    with pytest.raises(ValueError) as e:
        synth.Generator(seed=-3)
    assert str(e.value) == cli_error(synth_cli, "generate", "--seed", "-3", "--out", out)
    with pytest.raises(ValueError) as e:
        synth.Generator(backend="foo")
    assert str(e.value) == cli_error(synth_cli, "generate", "--backend", "foo", "--out", out)
    bad_scene = tmp_path / "bad.toml"
    bad_scene.write_text('[camera]\nfocal_mm = { distribution = "log-uniform", min = 50.0, max = 10.0 }\n')
    with pytest.raises(ValueError) as e:
        synth.Generator(scene=bad_scene)
    assert str(e.value) == cli_error(synth_cli, "generate", "--scene", bad_scene, "--out", out)
    assert not out.exists()
    with pytest.raises(ValueError, match="must pair up"):
        synth.solve(np.zeros((5, 2)), np.zeros((4, 3)), f_px=500, image_size=(64, 64))
    with pytest.raises(ValueError) as e:
        synth.solve(np.zeros((6, 2)), np.zeros((6, 3)), f_px=500, image_size=(64, 64),
                    loss="cauchy", loss_scale_px=-1)
    assert "--loss-scale-px must be a positive number of pixels" in str(e.value)
    with pytest.raises(ValueError):
        synth.solve(np.zeros((6, 2)), np.zeros((6, 3)), f_px=float("nan"), image_size=(64, 64))
    with pytest.raises(ValueError) as e:
        synth.eval(tmp_path / "nodata", [])
    assert str(e.value) == cli_error(synth_cli, "eval", "--gt", tmp_path / "nodata",
                                     "--pred", bad_scene)
    with pytest.raises(FileNotFoundError):
        synth.eval(tmp_path / "nodata", tmp_path / "missing.jsonl")
    with pytest.raises(ValueError, match="non-negative"):
        synth.Generator(category="chair", size=(32, 32)).sample(-1)


def test_a_failed_solve_is_a_record_not_an_exception():
    # Three points cannot give a pose: the solver record says why, as the CLI writes it.
    got = synth.solve(np.zeros((3, 2)), np.zeros((3, 3)), f_px=500, image_size=(64, 64))
    assert got["R"] is None and got["f_px"] is None
    assert got["solver"]["status"] == "failed"
    assert got["solver"]["message"]


LOADER_SCRIPT = """
import hashlib, json, sys
import numpy as np
import torch
from synth.torch import SyntheticDataset

start_method, n = sys.argv[1], int(sys.argv[2])
ds = SyntheticDataset(n, category="bed", size=(40, 30), seed=9)
loader = torch.utils.data.DataLoader(
    ds, batch_size=None, num_workers=2, multiprocessing_context=start_method
)
seen = []
for item in loader:
    digest = hashlib.sha256()
    for key in ("rgb", "location_field", "mask", "depth"):
        digest.update(np.asarray(item[key]).tobytes())
    seen.append([item["annotation"]["image_id"], digest.hexdigest()])
print(json.dumps(seen))
"""


def run_loader(start_method: str, n=7):
    """[(index, sha256 of the arrays)] as a DataLoader with 2 workers yields them, in a fresh
    interpreter that has opened no device before its workers start (as in training)."""
    result = subprocess.run(
        [sys.executable, "-c", LOADER_SCRIPT, start_method, str(n)],
        capture_output=True, text=True, timeout=600,
        env={**os.environ, "NODEVICE_SELECT": "1"},
    )
    assert result.returncode == 0, result.stderr
    return [tuple(pair) for pair in json.loads(result.stdout.strip().splitlines()[-1])]


def digest_of(sample) -> str:
    digest = hashlib.sha256()
    for key in ("rgb", "location_field", "mask", "depth"):
        digest.update(sample[key].tobytes())
    return digest.hexdigest()


def torch_or_skip():
    try:
        import torch  # noqa: F401
    except ImportError:
        if os.environ.get("SYNTH_REQUIRE_PYTHON_MODULE"):
            raise
        pytest.skip("torch is not installed")


def test_a_dataloader_with_2_workers_yields_every_index_once_the_same_with_fork_and_spawn():
    torch_or_skip()
    forked = run_loader("fork")
    spawned = run_loader("spawn")
    indices = [index for index, _ in forked]
    assert sorted(indices) == list(range(7)), "every index exactly once"
    assert dict(forked) == dict(spawned), "the same bytes with fork and spawn"
    gen = synth.Generator(category="bed", size=(40, 30), seed=9)
    for i in (0, 3, 6):
        assert dict(forked)[i] == digest_of(gen.sample(i))


def test_the_torch_dataset_splits_like_shards_and_collates():
    torch_or_skip()
    import torch
    from synth.torch import SyntheticDataset, collate

    ds = SyntheticDataset(10, category="chair", size=(32, 24), rank=1, world_size=2)
    # No DataLoader: one worker, shard 1 of 2.
    assert ds.shard() == (1, 2)
    assert list(ds.indices()) == list(range(5, 10))
    items = list(ds)
    assert [i["annotation"]["image_id"] for i in items] == list(range(5, 10))
    batch = collate(items[:3])
    assert batch["rgb"].shape == (3, 24, 32, 3) and batch["rgb"].dtype == torch.uint8
    assert batch["location_field"].dtype == torch.float32
    assert len(batch["annotation"]) == 3
    with pytest.raises(ValueError) as e:
        SyntheticDataset(10, category="chiar")
    assert "unknown category 'chiar'" in str(e.value)
