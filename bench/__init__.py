"""pytest-benchmark suites (see conftest.py): pytest bench/ --benchmark-only."""
