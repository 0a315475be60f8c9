"""Read a synth dataset from Python: images, location fields, masks and annotations as numpy
arrays, and the same samples as a PyTorch ``Dataset``. (Formerly the ``synth_dataset``
package, which still imports as a shim.)

A dataset root (written by ``synth generate``) holds ``annotations.jsonl`` (one image record per
line), ``manifest.json``, and per image ``rgb/*.png``, ``lf/*.exr`` (float32 channels R, G, B =
object X, Y, Z in metres), ``mask/*.png`` (instance ids, 0 = background) and ``depth/*.exr``
(float32 channel Y, camera z in metres). Conventions (OpenCV camera, ``X_cam = R X_obj + t``,
continuous pixel coordinates) are in the manifest and ``docs/conventions.md``.

    >>> from synth.dataset import SynthDataset
    >>> ds = SynthDataset("generated/chair")
    >>> image, lf, mask, ann = ds[0]
    >>> image.shape, lf.shape, mask.shape        # (H, W, 3) uint8, (H, W, 3) float32, (H, W)
    >>> ann["objects"][0]["R"], ann["f_px"]

Dependencies: numpy, OpenCV (``opencv-python-headless``) for PNG, and the OpenEXR package
(>= 3.3) for EXR. PyTorch is imported only by :func:`torch_dataset`.
"""

from __future__ import annotations

import json
from collections import namedtuple
from pathlib import Path

import numpy as np

__all__ = [
    "Camera",
    "Sample",
    "SynthDataset",
    "camera",
    "read_annotations",
    "read_exr_channels",
    "read_location_field",
    "read_depth",
    "read_mask",
    "read_rgb",
    "torch_dataset",
]

Sample = namedtuple("Sample", ["image", "location_field", "mask", "annotation"])
Sample.__doc__ = """One sample: ``image`` (H, W, 3) uint8 RGB; ``location_field`` (H, W, 3)
float32 object XYZ in metres (0 on background); ``mask`` (H, W) instance ids (0 = background);
``annotation`` the image's record from ``annotations.jsonl`` (a dict)."""

Camera = namedtuple("Camera", ["K", "model", "dist_coeffs"])
Camera.__doc__ = """An image's camera in OpenCV's form: ``K`` (3, 3) float64 ``[[fx, skew, cx],
[0, fy, cy], [0, 0, 1]]``; ``model`` ``"pinhole"`` (no distortion), ``"standard"`` (for
``cv2.projectPoints`` / ``cv2.undistortPoints``: ``dist_coeffs`` ``(k1, k2, p1, p2, k3)`` or the
rational 8) or ``"fisheye"`` (for ``cv2.fisheye``: ``dist_coeffs`` ``(k1, k2, k3, k4)``);
``dist_coeffs`` float64, empty for a pinhole. docs/cameras.md has the conventions."""


def camera(record: dict) -> Camera:
    """The camera of an image record (a line of ``annotations.jsonl``)."""
    K = np.asarray(record["K"], dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"image {record.get('image_id')}: K is not 3x3: {record['K']}")
    distortion = record.get("distortion")
    if distortion is None or distortion["model"] == "none":
        return Camera(K, "pinhole", np.zeros(0))
    model = distortion["model"]
    if model not in ("standard", "fisheye"):
        raise ValueError(f"image {record.get('image_id')}: unknown distortion model {model!r}")
    return Camera(K, model, np.asarray(distortion["coefficients"], dtype=np.float64))


def read_annotations(root) -> list[dict]:
    """The records of ``<root>/annotations.jsonl``, in file order."""
    path = Path(root) / "annotations.jsonl"
    records = []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{number}: {e}") from None
    return records


def read_exr_channels(path) -> dict[str, np.ndarray]:
    """Every channel of an EXR file by name, each an (H, W) float32 array."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {
            name: np.asarray(channel.pixels, dtype=np.float32)
            for name, channel in f.channels().items()
        }


def read_location_field(path) -> np.ndarray:
    """A location-field EXR as an (H, W, 3) float32 array of object X, Y, Z (metres)."""
    channels = read_exr_channels(path)
    missing = [c for c in "RGB" if c not in channels]
    if missing:
        raise ValueError(f"{path}: no channel(s) {missing}; a location field has R, G, B")
    return np.stack([channels["R"], channels["G"], channels["B"]], axis=-1)


def read_depth(path) -> np.ndarray:
    """A depth EXR as an (H, W) float32 array of camera z in metres (0 on background)."""
    channels = read_exr_channels(path)
    if "Y" not in channels:
        raise ValueError(f"{path}: no channel Y; depth is stored as Y")
    return channels["Y"]


def _imread(path, flags):
    import cv2

    data = cv2.imread(str(path), flags)
    if data is None:
        raise FileNotFoundError(f"{path}: cannot read the image")
    return data


def read_rgb(path) -> np.ndarray:
    """An RGB PNG as an (H, W, 3) uint8 array (RGB order)."""
    import cv2

    return _imread(path, cv2.IMREAD_COLOR)[:, :, ::-1].copy()


def read_mask(path) -> np.ndarray:
    """An instance mask PNG as an (H, W) array of ids (uint8, or uint16 past 255 objects)."""
    import cv2

    mask = _imread(path, cv2.IMREAD_UNCHANGED)
    if mask.ndim != 2:
        raise ValueError(f"{path}: an instance mask is single-channel, got shape {mask.shape}")
    return mask


class SynthDataset:
    """The samples of a dataset root, in ``annotations.jsonl`` order, as numpy arrays.

    ``ds[i]`` is a :data:`Sample`; ``ds.depth(i)`` the depth map; ``ds.manifest`` the parsed
    ``manifest.json``; ``ds.annotations`` every record. Files are read on access.
    """

    def __init__(self, root):
        self.root = Path(root)
        manifest = self.root / "manifest.json"
        with open(manifest, encoding="utf-8") as f:
            self.manifest = json.load(f)
        self.annotations = read_annotations(self.root)

    def __len__(self) -> int:
        return len(self.annotations)

    def _path(self, record: dict, key: str) -> Path:
        return self.root / record[key]

    def __getitem__(self, index: int) -> Sample:
        record = self.annotations[index]
        image = read_rgb(self._path(record, "rgb"))
        lf = read_location_field(self._path(record, "lf"))
        mask = read_mask(self._path(record, "mask"))
        expected = (record["height"], record["width"])
        for name, array in (("rgb", image), ("lf", lf), ("mask", mask)):
            if array.shape[:2] != expected:
                raise ValueError(
                    f"{self._path(record, name)}: is {array.shape[1]}x{array.shape[0]}, "
                    f"annotations.jsonl says {expected[1]}x{expected[0]}"
                )
        return Sample(image, lf, mask, record)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def camera(self, index: int) -> Camera:
        """The camera of sample ``index`` (:func:`camera`)."""
        return camera(self.annotations[index])

    def depth(self, index: int) -> np.ndarray:
        """The depth map of sample ``index``: (H, W) float32 camera z in metres."""
        return read_depth(self._path(self.annotations[index], "depth"))


def torch_dataset(root, transform=None):
    """The dataset as a ``torch.utils.data.Dataset`` (PyTorch is imported here, not before).

    Items are dicts: ``image`` (3, H, W) float32 in [0, 1]; ``location_field`` (3, H, W) float32
    metres; ``mask`` (H, W) int64 instance ids; ``annotation`` the record (a dict: use a
    ``collate_fn`` that keeps it, e.g. ``lambda batch: batch``). ``transform``, if given, is
    applied to each item dict.
    """
    import torch
    from torch.utils.data import Dataset

    class SynthTorchDataset(Dataset):
        """A synth dataset root as a PyTorch map-style dataset."""

        def __init__(self):
            self.samples = SynthDataset(root)

        def __len__(self):
            return len(self.samples)

        def __getitem__(self, index):
            image, lf, mask, record = self.samples[index]
            item = {
                "image": torch.from_numpy(image.transpose(2, 0, 1).astype(np.float32) / 255.0),
                "location_field": torch.from_numpy(np.ascontiguousarray(lf.transpose(2, 0, 1))),
                "mask": torch.from_numpy(mask.astype(np.int64)),
                "annotation": record,
            }
            return transform(item) if transform is not None else item

    return SynthTorchDataset()
