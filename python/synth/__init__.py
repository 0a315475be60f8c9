"""synth from Python: render samples in process, run Stage 2 on arrays, score predictions, and
read datasets that ``synth generate`` wrote.

    >>> import synth
    >>> gen = synth.Generator(category="chair", seed=7, size=(256, 192))
    >>> s = gen.sample(3)                      # sample 3 of `synth generate --seed 7 ...`
    >>> s["rgb"].shape, s["rgb"].dtype         # (192, 256, 3) uint8
    >>> s["annotation"]["objects"][0]["R"]     # the record of annotations.jsonl

* :class:`Generator` renders sample ``i`` of a run, byte for byte the sample
  ``synth generate`` writes as its ``i``-th with the same settings, as numpy arrays.
* :func:`solve` is ``synth solve`` on one object's correspondences; :func:`eval` is
  ``synth eval --json`` on a list of records.
* :mod:`synth.torch` streams samples into a PyTorch ``DataLoader`` (torch is imported there
  only); :mod:`synth.dataset` reads a dataset directory (the former ``synth_dataset``).

Arguments are checked by the command line's own code: bad input raises ``ValueError`` (or
``FileNotFoundError`` for a missing file) with the CLI's message. See docs/python.md.
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterable, Iterator, Optional, Sequence, Tuple, Union

__all__ = ["Generator", "SampleStream", "eval", "shard_range", "solve", "__version__"]

__version__ = "0.1.0"

_PathLike = Union[str, "os.PathLike[str]"]


def _load_native():
    """The compiled part, imported on first use so that :mod:`synth.dataset` works alone."""
    try:
        from . import _native as native
    except ImportError as e:
        raise ImportError(
            "synth's compiled module (synth._native) is missing: install the package with "
            "`pip install ./python` from the synth repository (needs a Rust toolchain)"
        ) from e
    return native


def _size_text(size) -> str:
    if isinstance(size, str):
        return size
    width, height = size
    return f"{int(width)}x{int(height)}"


def _objects_text(objects) -> str:
    if isinstance(objects, str):
        return objects
    if isinstance(objects, int):
        return str(objects)
    low, high = objects
    return f"{int(low)}..{int(high)}"


def _generate_argv(
    category=None,
    scene=None,
    seed=None,
    size=None,
    objects=None,
    models=None,
    backend=None,
    backgrounds=None,
    up=None,
    front=None,
    scale_from=None,
    unit_m=None,
    on_bad_model=None,
    model_weights=None,
    model_cache_mb=None,
    threads=None,
) -> list:
    """The ``synth generate`` flags of these settings."""
    argv = []

    def flag(name, value):
        if value is not None:
            argv.extend([name, str(value)])

    flag("--category", category)
    flag("--scene", os.fspath(scene) if scene is not None else None)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise TypeError(f"seed must be an int, got {type(seed).__name__}")
        flag("--seed", seed)
    flag("--size", _size_text(size) if size is not None else None)
    flag("--objects", _objects_text(objects) if objects is not None else None)
    flag("--models", os.fspath(models) if models is not None else None)
    flag("--backend", backend)
    flag("--backgrounds", os.fspath(backgrounds) if backgrounds is not None else None)
    flag("--up", up)
    flag("--front", front)
    flag("--scale-from", scale_from)
    flag("--unit-m", repr(float(unit_m)) if unit_m is not None else None)
    flag("--on-bad-model", on_bad_model)
    flag("--model-weights", os.fspath(model_weights) if model_weights is not None else None)
    flag("--threads", threads)
    flag("--model-cache-mb", model_cache_mb)
    return argv


def shard_range(n: int, index: int, count: int) -> Tuple[int, int]:
    """``(start, end)``: the samples shard ``index`` of ``count`` renders in a run of ``n``,
    as ``synth generate --shard index/count`` splits it (contiguous blocks)."""
    return _load_native().shard_range(n, index, count)


class Generator:
    """Renders the samples of one run configuration, in memory and in any order.

    The keywords are ``synth generate``'s flags: ``category`` (chair, table, sofa, bed, car),
    ``scene`` (a TOML scene file), ``seed`` (default 0), ``size`` (``(width, height)`` or
    ``"WxH"``), ``objects`` (``n``, ``(min, max)`` or ``"min..max"``), ``models`` (a folder
    of OBJ / glTF files, with ``up``, ``front``, ``scale_from``, ``unit_m``,
    ``on_bad_model``, ``model_weights``), ``backgrounds`` (a folder of photos), ``backend``
    (auto, vulkan, gl, metal, dx12), ``model_cache_mb`` and ``threads`` (the assembling
    threads of a :meth:`stream`, ``--threads``; the bytes do not depend on it).

    The settings are checked, and a model library or photo folder loaded, when the generator
    is made; the graphics device is opened by the first :meth:`sample` (a :meth:`stream`
    opens its own). A generator is not shared between threads; make one per process.
    """

    def __init__(
        self,
        category: Optional[str] = None,
        scene: Optional[_PathLike] = None,
        seed: Optional[int] = None,
        size: Union[None, str, Tuple[int, int]] = None,
        models: Optional[_PathLike] = None,
        backend: Optional[str] = None,
        *,
        objects: Union[None, int, str, Tuple[int, int]] = None,
        backgrounds: Optional[_PathLike] = None,
        up: Optional[str] = None,
        front: Optional[str] = None,
        scale_from: Optional[str] = None,
        unit_m: Optional[float] = None,
        on_bad_model: Optional[str] = None,
        model_weights: Optional[_PathLike] = None,
        model_cache_mb: Optional[int] = None,
        threads: Optional[int] = None,
    ):
        self.settings = dict(
            category=category,
            scene=scene,
            seed=seed,
            size=size,
            models=models,
            backend=backend,
            objects=objects,
            backgrounds=backgrounds,
            up=up,
            front=front,
            scale_from=scale_from,
            unit_m=unit_m,
            on_bad_model=on_bad_model,
            model_weights=model_weights,
            model_cache_mb=model_cache_mb,
            threads=threads,
        )
        self._inner = _load_native().Generator(_generate_argv(**self.settings))

    def sample(self, index: int) -> dict:
        """Sample ``index``: a dict of ``rgb`` (H, W, 3) uint8, ``location_field`` (H, W, 3)
        float32 object XYZ in metres (0 on the background), ``mask`` (H, W) uint8 instance ids
        (0 = background), ``depth`` (H, W) float32 camera z in metres (0 on the background)
        and ``annotation``, the sample's record of ``annotations.jsonl`` (a dict).

        The interpreter is released while the sample renders."""
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise ValueError(f"sample index {index!r}: must be a non-negative integer")
        return self._inner.sample(index)

    def stream(self, n: int, shard: Tuple[int, int] = (0, 1)) -> "SampleStream":
        """The samples of shard ``(k, count)`` of a run of ``n`` (all of them by default), in
        order, rendered ahead by the library's pipeline on threads of its own. Iterate it, and
        ``close()`` it (or use ``with``) to stop early."""
        index, count = shard
        return SampleStream(self._inner.stream(n, index, count))

    @property
    def adapter(self) -> Optional[str]:
        """The graphics adapter, once :meth:`sample` has opened it."""
        return self._inner.adapter

    @property
    def draw_key(self) -> str:
        """The run's draw key, as ``manifest.json`` records it."""
        return self._inner.draw_key

    @property
    def size(self) -> Tuple[int, int]:
        """Image ``(width, height)``."""
        return self._inner.size


class SampleStream:
    """Samples of :meth:`Generator.stream`, in order; each is a dict as :meth:`Generator.sample`
    returns."""

    def __init__(self, inner):
        self._inner = inner

    def __iter__(self) -> Iterator[dict]:
        return self

    def __next__(self) -> dict:
        item = self._inner.__next__()
        if item is None:
            raise StopIteration
        return item

    def close(self) -> None:
        """Stops rendering and waits for the stream's threads."""
        self._inner.close()

    def __enter__(self) -> "SampleStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _float_list(array, name: str, columns: Optional[int]) -> list:
    import numpy as np

    values = np.asarray(array, dtype=np.float64)
    if columns is None:
        if values.ndim != 1:
            raise ValueError(f"{name}: expected a vector, got shape {values.shape}")
    elif values.ndim != 2 or values.shape[1] != columns:
        raise ValueError(f"{name}: expected shape (N, {columns}), got {values.shape}")
    return values.tolist()


def solve(
    points_2d=None,
    points_3d=None,
    *,
    vector19=None,
    f_px: Optional[float] = None,
    f_mm: Optional[float] = None,
    image_size: Tuple[int, int],
    principal_point: Optional[Tuple[float, float]] = None,
    bbox: Optional[Sequence[float]] = None,
    loss: str = "squared",
    loss_scale_px: Optional[float] = None,
    robust_form: Optional[str] = None,
    ransac: bool = False,
    ransac_threshold: Optional[float] = None,
    ransac_threshold_px: Optional[float] = None,
    seed: int = 0,
    fixed_focal: bool = False,
    no_refine: bool = False,
    max_iterations: Optional[int] = None,
) -> dict:
    """Stage 2 on one object: ``synth solve`` on a predictions line holding it.

    Give either ``points_2d`` (N, 2) pixels with ``points_3d`` (N, 3) object-frame metres, or
    ``vector19`` (the 8 projected box corners then the 3 dimensions), the predicted focal
    length (``f_px``, or ``f_mm`` on the 32 mm sensor), ``image_size`` ``(width, height)`` and
    optionally the principal point (default the image centre). The other keywords are
    ``synth solve``'s flags.

    Returns a dict: ``R`` (3, 3) and ``t`` (3,) (``X_cam = R X_obj + t``) and ``f_px``, or
    ``None`` for each when the object was not solved; ``solver``, the solver record (status,
    method, loss, iterations, costs, RMSE, ...); and ``record``, the object's solved record
    as ``synth solve`` writes it.
    """
    import numpy as np

    width, height = image_size
    obj: dict = {"instance_id": 1}
    if bbox is not None:
        obj["bbox"] = _float_list(bbox, "bbox", None)
    if vector19 is not None:
        if points_2d is not None or points_3d is not None:
            raise ValueError("give vector19 or points_2d and points_3d, not both")
        obj["vector19"] = _float_list(vector19, "vector19", None)
    else:
        if points_2d is None or points_3d is None:
            raise ValueError("give points_2d and points_3d, or vector19")
        p2 = _float_list(points_2d, "points_2d", 2)
        p3 = _float_list(points_3d, "points_3d", 3)
        if len(p2) != len(p3):
            raise ValueError(
                f"points_2d has {len(p2)} points and points_3d {len(p3)}: they must pair up"
            )
        obj["points"] = [a + b for a, b in zip(p2, p3)]
    record: dict = {"image_id": 0, "width": int(width), "height": int(height)}
    if f_px is not None:
        record["f_px"] = float(f_px)
    if f_mm is not None:
        record["f_mm"] = float(f_mm)
    if principal_point is not None:
        record["cx"], record["cy"] = (float(v) for v in principal_point)
    record["objects"] = [obj]
    # Values go as `--flag=value`, so that a negative one reaches the CLI's own range check
    # instead of reading as a flag.
    argv = ["--loss", loss, f"--seed={seed}"]
    if loss_scale_px is not None:
        argv.append(f"--loss-scale-px={float(loss_scale_px)!r}")
    if robust_form is not None:
        argv += ["--robust-form", robust_form]
    if ransac:
        argv.append("--ransac")
    if ransac_threshold is not None:
        argv.append(f"--ransac-threshold={float(ransac_threshold)!r}")
    if ransac_threshold_px is not None:
        argv.append(f"--ransac-threshold-px={float(ransac_threshold_px)!r}")
    if fixed_focal:
        argv.append("--fixed-focal")
    if no_refine:
        argv.append("--no-refine")
    if max_iterations is not None:
        argv += ["--max-iterations", str(int(max_iterations))]
    try:
        text = json.dumps(record, allow_nan=False)
    except ValueError:
        raise ValueError("the correspondences and focal length must be finite numbers") from None
    solved = json.loads(_load_native().solve_record(text, argv))["objects"][0]
    pose = solved.get("pose")
    return {
        "R": np.array(pose["R"], dtype=np.float64) if pose else None,
        "t": np.array(pose["t"], dtype=np.float64) if pose else None,
        "f_px": solved.get("f_px"),
        "solver": solved.get("solver"),
        "record": solved,
    }


def eval(
    gt: _PathLike,
    predictions: Union[_PathLike, Iterable[dict]],
    *,
    curve_steps: Optional[int] = None,
) -> dict:
    """``synth eval --json``: scores predictions (or solutions) against the dataset at ``gt``
    with the paper's metrics. ``predictions`` is a list of records (dicts, one per image, as in
    a predictions file) or the path of a predictions file. Returns the JSON report as a dict
    (``table``, ``acc_rt_curves``, ``objects``, ``unscored``, ``missed``, ...); with a list,
    its ``predictions`` is ``"<list>"`` and ``unscored`` lines count records from 1."""
    native = _load_native()
    steps = native.ACC_RT_CURVE_STEPS if curve_steps is None else int(curve_steps)
    if isinstance(predictions, (str, os.PathLike)):
        return json.loads(native.eval_file(os.fspath(gt), os.fspath(predictions), steps))
    try:
        texts = [json.dumps(record, allow_nan=False) for record in predictions]
    except ValueError:
        raise ValueError("prediction records must hold finite numbers (JSON has no NaN)") from None
    return json.loads(native.eval_lines(os.fspath(gt), texts, "<list>", steps))


def __getattr__(name: str) -> Any:
    if name == "torch":
        import importlib

        return importlib.import_module(".torch", __name__)
    raise AttributeError(f"module 'synth' has no attribute {name!r}")
