"""tests/bench imports the reach env, policy and detector helpers of tests/safety (bench_kit.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "safety"))

import pytest  # noqa: E402
from bench_kit import make_kit  # noqa: E402


@pytest.fixture(scope="session")
def kit(tmp_path_factory) -> dict:
    return make_kit(tmp_path_factory)
