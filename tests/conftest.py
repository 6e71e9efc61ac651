import os
import tempfile

# Generated textures go to a per-session cache so tests never depend on a user's cache.
os.environ.setdefault("BULLETRACE_CACHE", os.path.join(tempfile.gettempdir(), "bulletrace-test-cache"))


def pytest_collection_modifyitems(config, items):
    """Tests are ``integration`` unless their module (or they) say ``unit``: ``make test-fast`` runs
    the unit tests alone (pure functions, parsers, file formats: no flight, no training, no Ray)."""
    import pytest

    for item in items:
        if item.get_closest_marker("unit") is None:
            item.add_marker(pytest.mark.integration)
