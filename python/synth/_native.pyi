"""Types of the compiled part of synth (``synth._native``). Use the ``synth`` package's
wrappers (``synth.Generator``, ``synth.solve``, ``synth.eval``), which take keywords; these take
the command line's flags."""

from typing import Any, Dict, Iterator, List, Optional, Tuple

__version__: str
ACC_RT_CURVE_STEPS: int

Sample = Dict[str, Any]

def check_generate(argv: List[str]) -> None:
    """Checks ``synth generate`` flags (scene read and validated) without loading models or
    photos or opening a device; raises ValueError / FileNotFoundError with the CLI's message."""

def shard_range(n: int, index: int, count: int) -> Tuple[int, int]:
    """The samples ``[start, end)`` of shard ``index`` of ``count`` in a run of ``n``."""

def solve_record(record: str, argv: List[str]) -> str:
    """``synth solve`` with flags ``argv`` on one predictions line (JSON); the solved line."""

def eval_lines(gt: str, lines: List[str], label: str, curve_steps: int) -> str:
    """``synth eval --json`` on prediction lines (JSON, numbered from 1); the report (JSON)."""

def eval_file(gt: str, pred: str, curve_steps: int) -> str:
    """``synth eval --json`` on a predictions file; the report (JSON)."""

class Generator:
    """A run's configuration from ``synth generate`` flags; opens its device on the first
    ``sample``."""

    def __init__(self, argv: List[str]) -> None: ...
    def sample(self, index: int) -> Sample:
        """Sample ``index``: ``rgb``, ``location_field``, ``mask``, ``depth``, ``annotation``."""
    def stream(self, n: int, index: int, count: int) -> "SampleStream":
        """The samples of shard ``index`` of ``count`` of a run of ``n``, in order."""
    @property
    def adapter(self) -> Optional[str]: ...
    @property
    def draw_key(self) -> str: ...
    @property
    def size(self) -> Tuple[int, int]: ...

class SampleStream:
    """Samples of one shard, in order."""

    def __iter__(self) -> Iterator[Sample]: ...
    def __next__(self) -> Sample: ...
    def close(self) -> None:
        """Stops rendering and waits for the stream's thread."""
