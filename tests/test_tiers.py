"""The two tiers (tests/conftest.py): `make test` runs the fast tier, `make check` everything.

What the fast tier must hold, as issue 37 states it: the derivation of each seed vehicle, a
generated controller built with -Wall -Wextra -Werror, a closed loop on each backend, the spec
errors, the real-robot fields, one firmware run under qemu, one Dask study, the docs check.
Real collections of the suite (``pytest --collect-only``), one per tier: every FAST entry
names a test that exists, and each item below is in the fast tier.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import conftest

ROOT = Path(__file__).resolve().parent.parent

MUST_BE_FAST = (
    # the derivation of each seed vehicle against the paper (Sec. 5)
    "tests/test_derivation.py::test_unicycle_general_setpoint_matches_eq_trafo_unicycle",
    "tests/test_derivation.py::test_kinematic_car_origin_matches_eq_trafo_car_and_eq_approx_car",
    "tests/test_derivation.py::test_one_trailer_matches_eq_trafo_1trailer",
    "tests/test_derivation.py::test_two_trailers_match_sec_5_4_and_eq_approx_2trailer",
    # a generated controller built with -Wall -Wextra -Werror, both backends
    "tests/test_codegen_build.py::test_build_warning_free_and_prefixed[riccati]",
    "tests/test_codegen_build.py::test_build_warning_free_and_prefixed[ipopt]",
    # a closed loop on each backend (the paper's parallel parking), and the quadratic stall
    "tests/test_closed_loop.py::test_car_parallel_parking[riccati]",
    "tests/test_closed_loop.py::test_car_parallel_parking[ipopt]",
    "tests/test_closed_loop.py::test_quadratic_car_stalls[riccati]",
    # the spec errors
    "tests/test_spec_errors.py::test_bad_spec_gives_one_error_line_and_exit_2[unknown_field]",
    # the real-robot fields: tolerance, noise, delay, rates, path rows, all at once
    "tests/test_tolerance.py::test_every_real_robot_field_at_once",
    "tests/test_delay.py::test_one_sample_delay_compensated[kinematic_car-riccati]",
    "tests/test_path_constraints.py::test_hitch_limit_holds_and_the_trailer_parks[riccati]",
    # one firmware run under qemu
    "tests/test_firmware.py::test_firmware_runs_the_host_demos_closed_loop[unicycle]",
    # one Dask study
    "tests/test_study.py::test_local_cluster_study",
    # the docs check
    "tests/test_docs.py::test_spec_page_is_current",
)


def collect(*markers: str) -> list[set[str]]:
    """The node ids each ``-m marker`` selects (the collections run side by side)."""
    procs = [subprocess.Popen([sys.executable, "-m", "pytest", "--collect-only", "-q",
                               "-p", "no:cacheprovider", "-m", m, "tests"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for m in markers]
    out = []
    for p in procs:
        text, _ = p.communicate(timeout=300)
        assert p.returncode == 0, text
        out.append({ln for ln in text.splitlines() if "::" in ln})
    return out


@pytest.fixture(scope="module")
def tiers() -> tuple[set[str], set[str]]:
    fast, acceptance = collect("not acceptance", "acceptance")
    return fast, acceptance


def test_the_fast_tier_holds_what_the_issue_asks(tiers):
    fast, acceptance = tiers
    missing = [t for t in MUST_BE_FAST if t not in fast]
    assert not missing, missing
    assert not fast & acceptance
    assert 0.25 * len(fast | acceptance) < len(fast) < len(fast | acceptance)


def test_every_fast_entry_names_a_test(tiers):
    fast, acceptance = tiers
    names = {}
    for nodeid in fast | acceptance:
        path, name = nodeid.split("::", 1)
        names.setdefault(Path(path).stem, set()).update({name, name.split("[", 1)[0]})
    stale = []
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        text = path.read_text(encoding="utf-8")
        if "\nFAST = " not in text:
            continue
        module = __import__(path.stem)
        for entry in conftest.fast_names(module):
            if entry not in names.get(path.stem, ()):
                stale.append(f"{path.name}: {entry}")
    assert not stale, stale
