"""Where the tests find the real data sets: ``../shared/data`` beside the checkout.

``TOPO_NAV_DATA`` points elsewhere. The project never copies these files in; a test that
needs one is skipped with :func:`needs` where the folder is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("TOPO_NAV_DATA", REPO.parent / "shared" / "data"))
TUM = DATA / "tum-fr3-long-office"
NORDLAND = DATA / "nordland-64x32"


def needs(path: Path) -> pytest.MarkDecorator:
    """Skip the test where ``path`` (one of the data sets above) is not present."""
    return pytest.mark.skipif(not path.exists(), reason=f"needs the shared data set {path}")
