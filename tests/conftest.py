"""Fixtures shared by the test modules."""

import pytest
from standins import TinyNet

from rgbdvs.models import MODEL_REGISTRY


@pytest.fixture
def tiny_model(monkeypatch):
    """The stand-in model under the name "tiny" (``standins.tiny_config``), for this test only."""
    monkeypatch.setitem(MODEL_REGISTRY, "tiny", TinyNet)
