"""Register a synth COCO export in detectron2, with box-corner keypoints and camera keys.

    synth generate --category chair --n 1000 --out generated/chair
    synth export coco generated/chair              # -> generated/chair/coco.json
    python examples/detectron2_register.py generated/chair

Then train a Keypoint R-CNN on "synth_chair" with the config lines printed below. detectron2
adds 0.5 to keypoint coordinates on load; synth writes ``u - 0.5`` so that the loaded keypoints
are the exact projected corners in continuous pixel coordinates. The per-annotation keys f_px,
K, R, t, dims and box_corners_2d travel through ``extra_annotation_keys`` into the dataset
dicts (for GP2C's Stage 2 or for evaluation).
"""

import json
import sys
from pathlib import Path

EXTRA_KEYS = ["f_px", "K", "R", "t", "dims", "box_corners_2d", "instance_id", "model_id"]


def flip_map(names):
    """Horizontal flips mirror the object: corner x-... swaps with x+... (same y, z)."""
    pairs = []
    for name in names:
        if name.startswith("x-"):
            pairs.append((name, "x+" + name[2:]))
    return pairs


def register(name, dataset_root, json_file=None):
    from detectron2.data import DatasetCatalog, MetadataCatalog
    from detectron2.data.datasets import load_coco_json

    root = Path(dataset_root)
    json_file = Path(json_file) if json_file else root / "coco.json"
    with open(json_file, encoding="utf-8") as f:
        coco = json.load(f)
    category = coco["categories"][0]
    names = category["keypoints"]
    DatasetCatalog.register(
        name,
        lambda: load_coco_json(str(json_file), str(root), name, extra_annotation_keys=EXTRA_KEYS),
    )
    MetadataCatalog.get(name).set(
        json_file=str(json_file),
        image_root=str(root),
        evaluator_type="coco",
        keypoint_names=names,
        keypoint_flip_map=flip_map(names),
        # Skeleton (1-based in COCO) as detectron2's drawing rules: (name_a, name_b, colour).
        keypoint_connection_rules=[
            (names[a - 1], names[b - 1], (255, 160, 0)) for a, b in category["skeleton"]
        ],
    )
    return len(names)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    root = Path(sys.argv[1])
    name = f"synth_{root.name}"
    num_keypoints = register(name, root)
    print(f"registered {name!r}; config:")
    print(f"  DATASETS.TRAIN = ('{name}',)")
    print("  INPUT.MASK_FORMAT = 'bitmask'          # RLE masks")
    print("  MODEL.KEYPOINT_ON = True")
    print(f"  MODEL.ROI_KEYPOINT_HEAD.NUM_KEYPOINTS = {num_keypoints}")
    print(f"  TEST.KEYPOINT_OKS_SIGMAS = {[0.05] * num_keypoints}")
    from detectron2.data import DatasetCatalog

    dicts = DatasetCatalog.get(name)
    print(f"  {len(dicts)} images; first annotation keys: {sorted(dicts[0]['annotations'][0])}")


if __name__ == "__main__":
    main()
