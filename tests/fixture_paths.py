"""The committed render fixtures (tests/fixtures/), for the tests that read them."""

from pathlib import Path

import pytest

FIX = Path(__file__).parent / "fixtures"


def need_fixture(name: str) -> Path:
    """``tests/fixtures/<name>``, or skip the test when that fixture has not been rendered."""
    if not (FIX / name / "metadata.json").is_file():
        pytest.skip(f"fixture {name} not rendered (python -m render.fixtures)")
    return FIX / name
