"""Suite-wide checks."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import pytest

_TESTS = Path(__file__).parent
#: Gymnasium's own TimeLimit, as it was when the suite started.
_TIME_LIMIT = gymnasium.wrappers.TimeLimit


@pytest.fixture(autouse=True)
def _gymnasium_time_limit_is_unpatched(request):
    """Outside tests/train, Gymnasium's own ``TimeLimit`` must be in place.

    ``import rl_zoo3`` replaces it process-wide with one that reports ``truncated=False``
    when an episode terminates exactly at the limit (``rl_zoo3/gym_patches.py``). The
    exo_gym and baselines tests check Gymnasium's semantics (the native vector env
    truncates at the limit whether or not the episode also terminated), so a test module
    that imports rl_zoo3 at collection time would change what they see.
    """
    if Path(request.node.path).resolve().relative_to(_TESTS.resolve()).parts[0] != "train":
        patched = gymnasium.wrappers.TimeLimit is not _TIME_LIMIT
        assert not patched, (
            f"gymnasium.wrappers.TimeLimit is {gymnasium.wrappers.TimeLimit.__module__}."
            f"{gymnasium.wrappers.TimeLimit.__name__}: something imported rl_zoo3 before this test "
            "(import it inside the train tests, not at module level)"
        )
