"""The Python loader (synth.dataset in python/, imported here by its former name
synth_dataset) yields arrays that agree with the files as other readers see them and with the
annotations' geometry; its torch Dataset is tested where torch is installed (CI installs it)."""

import json
import os
import shutil
import sys
from pathlib import Path

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

try:
    # The installed package (pip install ./python), through its old name.
    import synth_dataset  # noqa: E402
except ImportError:
    # The reader is plain Python: without the package, read it from the source tree.
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))
    import synth_dataset  # noqa: E402

# The location field reprojected onto pixel centres (px).
LF_TOLERANCE_PX = 0.01


@pytest.fixture(scope="module")
def root(synth, tmp_path_factory):
    out = tmp_path_factory.mktemp("loader") / "ds"
    existing = os.environ.get("SYNTH_EXPORT_TEST_DATASET")
    if existing:
        shutil.copytree(existing, out)
    else:
        synth("generate", "--category", "table", "--n", "3", "--size", "96x72", "--out", out, "--quiet")
    return out


def test_samples_are_numpy_arrays_that_agree_with_opencv_and_the_annotations(root):
    ds = synth_dataset.SynthDataset(root)
    lines = [line for line in (root / "annotations.jsonl").read_text().splitlines() if line]
    assert len(ds) == len(lines) > 0
    assert ds.manifest["format_version"] >= 1
    for i, (image, lf, mask, ann) in enumerate(ds):
        assert ann == json.loads(lines[i])
        h, w = ann["height"], ann["width"]
        assert image.shape == (h, w, 3) and image.dtype == np.uint8
        assert lf.shape == (h, w, 3) and lf.dtype == np.float32
        assert mask.shape == (h, w)
        # OpenCV reads the same files: BGR image, BGR float location field.
        np.testing.assert_array_equal(image, cv2.imread(str(root / ann["rgb"]))[:, :, ::-1])
        np.testing.assert_array_equal(lf, cv2.imread(str(root / ann["lf"]), cv2.IMREAD_UNCHANGED)[:, :, ::-1])
        ids = sorted(int(v) for v in np.unique(mask) if v)
        assert ids == sorted(o["instance_id"] for o in ann["objects"] if o["px_count_visib"] > 0)
        depth = ds.depth(i)
        assert depth.shape == (h, w) and np.all((depth > 0) == (mask > 0))
        K = np.array(ann["K"])
        for obj in ann["objects"]:
            sel = mask == obj["instance_id"]
            cam = lf[sel].astype(np.float64) @ np.array(obj["R"]).T + np.array(obj["t"])
            uv = cam @ K.T
            uv = uv[:, :2] / uv[:, 2:]
            rows, cols = np.nonzero(sel)
            assert np.abs(uv - np.stack([cols + 0.5, rows + 0.5], -1)).max() < LF_TOLERANCE_PX
            np.testing.assert_allclose(depth[sel], cam[:, 2], rtol=1e-5)
    assert ds[-1].annotation["image_id"] == ds.annotations[-1]["image_id"]


def test_errors_name_the_file(root, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    with open(bad / "annotations.jsonl", "a") as f:
        f.write("{not json\n")
    with pytest.raises(ValueError, match=r"annotations.jsonl:\d+"):
        synth_dataset.SynthDataset(bad)
    with pytest.raises(FileNotFoundError):
        synth_dataset.SynthDataset(tmp_path / "missing")


def test_torch_dataset(root):
    torch = pytest.importorskip("torch")
    ds = synth_dataset.torch_dataset(root)
    item = ds[0]
    h, w = item["annotation"]["height"], item["annotation"]["width"]
    assert item["image"].shape == (3, h, w) and item["image"].dtype == torch.float32
    assert float(item["image"].max()) <= 1.0
    assert item["location_field"].shape == (3, h, w)
    assert item["mask"].dtype == torch.int64
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=lambda batch: batch)
    assert sum(len(b) for b in loader) == len(ds)
