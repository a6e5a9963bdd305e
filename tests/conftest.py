import numpy as np
import pytest


def _has_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "cli: writes figures, needs matplotlib (the cli extra)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the `cli`-marked tests where matplotlib is missing (the core is numpy-only)."""
    if _has_matplotlib():
        return
    skip = pytest.mark.skip(reason="needs matplotlib: pip install 'eyefuse[cli]'")
    for item in items:
        if "cli" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
