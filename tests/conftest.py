from __future__ import annotations

import pytest

from spwrap.plugins.registry import build_registry


@pytest.fixture(scope="session")
def registry():
    """The registry with every installed plugin (built-ins and entry points)."""
    return build_registry()
