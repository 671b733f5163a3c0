"""rgbdvs: a tested replication of Natan & Miura (ACPR 2021)."""

from rgbdvs.constants import CLASSES, MODALITY_CHANNELS, TASK_CHANNELS, VIEWS

__version__ = "0.1.0"
__all__ = ["CLASSES", "MODALITY_CHANNELS", "TASK_CHANNELS", "VIEWS", "__version__"]
