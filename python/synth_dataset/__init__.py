"""The former name of :mod:`synth.dataset` (the dataset reader), kept so that
``import synth_dataset`` goes on working; new code imports ``synth.dataset``."""

from synth.dataset import *  # noqa: F401,F403
from synth.dataset import __all__  # noqa: F401
