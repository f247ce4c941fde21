"""The suite's two tiers (README, "Two commands"; issue 37).

`make check` runs every test: the acceptance suite, what CI runs.  `make test` runs the fast
tier, ``-m "not acceptance"``, the part a contributor runs before a commit: every module is
still exercised there (tests/test_tiers.py checks what it must hold), the long closed loops,
yards, tunings and cross builds are not.

Which tier a test is in is written in its own module, in one way:
- a module without ``FAST`` is in the fast tier as a whole;
- a module with ``FAST = (...)`` has only the tests it names in the fast tier: a name is a
  test function (``"test_x"``: all its parameters) or one parametrized case
  (``"test_x[riccati]"``); ``FAST = ()`` puts the whole module in the acceptance tier.
Every other test gets the marker ``acceptance``.
"""
from __future__ import annotations

import pytest

ACCEPTANCE = "acceptance"


def pytest_configure(config):
    config.addinivalue_line(
        "markers", f"{ACCEPTANCE}: only in `make check` (the whole suite), not in the fast "
                   "tier `make test` (set by the module's FAST list, tests/conftest.py)")


def fast_names(module) -> tuple[str, ...] | None:
    """The module's FAST list, or None when the whole module is in the fast tier."""
    fast = getattr(module, "FAST", None)
    if fast is None:
        return None
    if isinstance(fast, str) or not all(isinstance(n, str) for n in fast):
        raise pytest.UsageError(f"{module.__name__}.FAST must be a tuple of test names")
    return tuple(fast)


def in_fast_tier(item) -> bool:
    module = getattr(item, "module", None)
    fast = fast_names(module) if module is not None else None
    if fast is None:
        return True
    return item.name in fast or getattr(item, "originalname", item.name) in fast


@pytest.hookimpl(tryfirst=True)      # before -m deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        if not in_fast_tier(item):
            item.add_marker(ACCEPTANCE)
