"""`synth generate --format webdataset` read by the webdataset package itself: `webdataset.WebDataset`
over the .tar shards yields every sample once, in order, with the members synth documents, and
the same bytes and arrays as the directory layout of the same run."""

import io
import json
import os
import pathlib
import tarfile

os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import OpenEXR  # noqa: E402
import webdataset as wds  # noqa: E402

RUN = ["--category", "chair", "--n", "7", "--seed", "3", "--size", "64x48", "--objects", "1..2"]
STREAMS = {"rgb.png": "rgb", "lf.exr": "lf", "mask.png": "mask", "depth.exr": "depth"}


def exr_file(path: pathlib.Path):
    """Every channel of an EXR file by name, through the OpenEXR package."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels, dtype=np.float32) for name, ch in f.channels().items()}


def exr_member(data: bytes, tmp_path: pathlib.Path):
    """An EXR member's channels (the OpenEXR package reads files, not bytes)."""
    path = tmp_path / "member.exr"
    path.write_bytes(data)
    return exr_file(path)


def png(data: bytes):
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


def test_webdataset_reads_the_shards_as_the_directory_layout(synth, tmp_path):
    directory = tmp_path / "dir"
    shards = tmp_path / "wds"
    synth("generate", *RUN, "--out", directory, "--quiet")
    synth("generate", *RUN, "--format", "webdataset", "--shard-size", "3", "--out", shards, "--quiet")

    manifest = json.loads((shards / "manifest.json").read_text())
    listed = manifest["webdataset"]["shards"]
    assert [s["file"] for s in listed] == [f"samples-{t:06d}.tar" for t in range(3)]
    assert [(s["first"], s["end"]) for s in listed] == [(0, 3), (3, 6), (6, 7)]
    assert not (shards / "annotations.jsonl").exists()
    assert sorted(p.name for p in (shards / "models").iterdir()) == sorted(
        p.name for p in (directory / "models").iterdir()
    )

    urls = [str(shards / s["file"]) for s in listed]
    lines = (directory / "annotations.jsonl").read_bytes().splitlines(keepends=True)
    records = [json.loads(line) for line in lines]
    seen = []
    for sample in wds.WebDataset(urls, shardshuffle=False):
        key = sample["__key__"]
        image_id = int(key)
        seen.append(image_id)
        record = records[image_id]
        assert set(sample) - {"__key__", "__url__", "__local_path__"} == {*STREAMS, "json"}
        # The annotation member is the directory layout's line, byte for byte.
        assert sample["json"] == lines[image_id]
        assert json.loads(sample["json"]) == record
        for member, field in STREAMS.items():
            assert sample[member] == (directory / record[field]).read_bytes(), (key, member)

        # The same arrays, decoded from the members and from the directory's files.
        rgb = png(sample["rgb.png"])
        np.testing.assert_array_equal(rgb, png((directory / record["rgb"]).read_bytes()))
        mask = png(sample["mask.png"])
        np.testing.assert_array_equal(mask, cv2.imread(str(directory / record["mask"]), cv2.IMREAD_UNCHANGED))
        for member, field, channels in [("lf.exr", "lf", "RGB"), ("depth.exr", "depth", "Y")]:
            got = exr_member(sample[member], tmp_path)
            want = exr_file(directory / record[field])
            assert sorted(got) == sorted(channels)
            for c in channels:
                np.testing.assert_array_equal(got[c], want[c])
        assert rgb.shape == (48, 64, 3) and (mask > 0).any()
    assert seen == list(range(7))

    # webdataset's own decoders: PNG to numpy, JSON to a dict.
    decoded = next(iter(wds.WebDataset(urls[:1], shardshuffle=False).decode("rgb8")))
    assert decoded["rgb.png"].shape == (48, 64, 3)
    assert decoded["json"]["image_id"] == 0


def test_tar_headers_are_fixed(synth, tmp_path):
    out = tmp_path / "wds"
    synth("generate", "--category", "table", "--n", "2", "--size", "32x24", "--format", "webdataset",
          "--out", out, "--quiet")
    with tarfile.open(out / "samples-000000.tar") as tar:
        members = tar.getmembers()
        assert [m.name for m in members] == [
            f"{i:06d}.{s}" for i in range(2) for s in [*STREAMS, "json"]
        ]
        for m in members:
            assert (m.mtime, m.uid, m.gid, m.uname, m.gname, m.mode) == (0, 0, 0, "", "", 0o644)
            assert m.isreg()
        record = json.load(io.BytesIO(tar.extractfile(members[4]).read()))
        assert record["image_id"] == 0
