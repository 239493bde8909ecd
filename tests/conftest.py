import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parent.parent

settings.register_profile("omnilab", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("omnilab")

os.environ.setdefault("OMNILAB_TESTING", "1")


@pytest.fixture
def root() -> Path:
    return ROOT
