import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parent.parent
# Opt-in suites: collected only when named on the command line (``.ci/run`` names them).
OPT_IN = (ROOT / "tests" / "browser", ROOT / "tests" / "full")

settings.register_profile("omnilab", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("omnilab")

os.environ.setdefault("OMNILAB_TESTING", "1")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    for folder in OPT_IN:
        if _inside(collection_path, folder):
            asked = [(config.invocation_params.dir / a.split("::")[0]).resolve() for a in config.args]
            if not any(_inside(a, folder) for a in asked):
                return True
    return None


@pytest.fixture
def root() -> Path:
    return ROOT
