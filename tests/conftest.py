"""Fixtures shared by the test modules."""

import pytest
from standins import TinyNet, install_models, install_scales

from rgbdvs.models import MODEL_REGISTRY


@pytest.fixture
def tiny_model(monkeypatch):
    """The stand-in model under the name "tiny" (``standins.tiny_config``), for this test only."""
    monkeypatch.setitem(MODEL_REGISTRY, "tiny", TinyNet)


@pytest.fixture
def tiny_models(monkeypatch):
    """The tiny models under the real names and the TINY scale, on real (tiny) generated sets: what
    the verbs of ``pipeline.Machine`` run on."""
    install_models(monkeypatch)
    install_scales(monkeypatch)
