"""bench/: one folder per topic, generated tables and hand-written findings in separate files
(issues 23 and 37).

`make bench` (python -m bench) writes only its tables: rendering a results.json made here
(real ``python -m bench --render`` in a fresh interpreter, into a temporary file) leaves every
file of bench/ byte for byte as it was, and the rendered text is only the generated banner,
headings, table rows and the run's key: value lines -- no hand-written prose inside the
renderer.  The top of bench/ holds only the package, the index and RESULTS.md; every topic
folder has its findings page README.md, and bench/README.md names every topic folder, every
Markdown file and every script of bench/.
"""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"
RUN_KEYS = ("date", "command", "machine", "software", "repetitions", "total benchmark wall time",
            "analysis")


def _side(median, **extra):
    return dict(median=median, p95=2 * median, max=3 * median, iters=7, iters_first=41, **extra)


def _agreement(agree, total, disagree=()):
    return dict(agree=agree, total=total, max_du=3.9e-6, max_rel_dvalue=1.8e-7,
                disagree_above_1e10=len(disagree), max_du_above_1e10=3.9e-6,
                max_rel_dvalue_above_1e10=1.8e-7, same_iters=100, non_ok=1,
                disagree=list(disagree), first_disagree=disagree[0]["step"] if disagree else None)


def results() -> dict:
    """A results.json in the layout bench/__main__.py writes, with numbers chosen here."""
    dis = [dict(rep=0, step=13, du=1.4e-6, value_a=2.312e-6, value_ref=2.313e-6, it_a=15, it_ref=8,
                st_a=1, st_ref=0),
           dict(rep=1, step=14, du=9.9e-6, value_a=1.0, value_ref=1.0, it_a=1, it_ref=1,
                st_a=0, st_ref=0)]
    car = dict(steps=61, reps=3,
               a=_side(0.0189, median_c=0.0187, first=0.4329, max_warm=0.1888, non_ok=3),
               b=dict(_side(0.0407, ratio_of_medians=2.16, median_of_ratios=2.07), **_agreement(183, 183)),
               c=dict(_side(0.0197, ratio_of_medians=1.02, median_of_ratios=1.09), **_agreement(182, 183, dis)),
               b_vs_c=dict(agree=180, total=183, max_du=3.9e-6),
               r=dict(_side(0.0004, median_c=0.0003, first=0.0115, max_warm=0.0059, non_ok=0),
                      agree=28, total=183, max_du=1.3e-2, ratio_a=47.25, ratio_b=101.75,
                      ratio_c=49.25))
    uni = dict(steps=61, reps=3,
               a=_side(0.0068, median_c=0.0066, first=0.0411, max_warm=0.0456, non_ok=0),
               b=dict(_side(0.0087, ratio_of_medians=1.19, median_of_ratios=1.32), **_agreement(183, 183)))
    timing = dict(OverallAlgorithm=2.0, ComputeSearchDirection=1.0, LinearSystemBackSolve=0.25,
                  ComputeAcceptableTrialPoint=0.5, **{"Function Evaluations": 0.125},
                  iterations=420, f_evals=500, g_evals=501, h_evals=421)
    perf = {"MUMPS (+gfortran)": 65.0, "BLAS/LAPACK": 6.0, "Ipopt": 6.0, "libc + kernel": 17.0,
            "generated functions + libm": 6.0}
    return {
        "machine": dict(nproc=2, cpu="Test CPU 9000", load=[0.51, 0.85, 0.95], python="3.11.7",
                        casadi="3.8.2", ipopt_runtime="3.11.9", kernel="6.1.0-test"),
        "reps": 3, "date": "2026-12-17 01:00 UTC", "argv": ["--only", "kinematic_car,unicycle"],
        "bench_wall_s": 197.4,
        "pipeline": {"kinematic_car": dict(H=60, derive_s=0.29, derive_med3_s=0.14, generate_s=0.05,
                                           import_s=0.41, make_s=2.35, c_bytes=168363),
                     "unicycle": dict(H=40, derive_s=0.24, derive_med3_s=0.10, generate_s=0.04,
                                      import_s=0.38, make_s=1.64, c_bytes=91433)},
        "size": {"20": dict(c_bytes=168363, make_s=2.67, generate_s=0.05),
                 "200": dict(c_bytes=168364, make_s=2.95, generate_s=0.06)},
        "closed_loop": {"kinematic_car": car, "unicycle": uni},
        "memory": {"kinematic_car": dict(demo_kib=11571, py_base_kib=26829, py_peak_kib=37580),
                   "unicycle": dict(demo_kib=11264, py_base_kib=26726, py_peak_kib=36557)},
        "profile": {"kinematic_car": dict(ipopt=dict(total=timing, first=dict(iterations=41), solves=61),
                                          perf=perf),
                    "unicycle": dict(ipopt=dict(total={}, first={}), perf=perf)},
    }


def _snapshot() -> dict:
    return {p.relative_to(BENCH).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(BENCH.rglob("*")) if p.is_file() and "__pycache__" not in p.parts}


def test_render_writes_only_tables_and_leaves_bench_alone(tmp_path):
    raw = tmp_path / "results.json"
    raw.write_text(json.dumps(results()), encoding="utf-8")
    out = tmp_path / "RESULTS.md"
    before = _snapshot()
    r = subprocess.run([sys.executable, "-m", "bench", "--render", "--results", str(raw), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _snapshot() == before            # the hand-written findings (and every other file) untouched
    text = out.read_text(encoding="utf-8")
    lines = text.splitlines()

    # the tables, with the numbers of the results.json above
    assert "| kinematic_car | 61×3 | 18.9 / 37.8 / 56.7 | 18.7 | 432.9 | 188.8 | 7 (41) |" in text
    assert "| unicycle | (b) | 183/183 | 3.9e-06 | 1.8e-07 | 0, 3.9e-06, 1.8e-07 | 100/183 | 0 / 1 | valid |" in text
    assert "| kinematic_car | (c) | 182/183 |" in text and "VOID for the disagreeing steps |" in text
    assert "| kinematic_car | 180/183 | 3.9e-06 |" in text                     # (b) vs (c)
    # the disagreeing steps of the first repetition only
    assert "| kinematic_car | (c) | 13 | 13 | 1.4e-06 | 2.312e-06 | 2.313e-06 | 15 / 8 | 1 / 0 |" in text
    # the shipped controller (r) on the same states; its ratios in the targets, and the step
    # limit is its steps' (the unicycle, without (r), falls back to (a))
    assert ("| kinematic_car | 0.4 / 0.8 / 1.2 | 0.3 | 11.5 | 5.9 | 7 (41) | 0 | 47.25 | 101.75 | 49.25 "
            "| 28/183 | 1.3e-02 |") in text
    assert "(r) the shipped riccati controller vs (b) MX (another algorithm) | kinematic_car 101.8× | yes |" in text
    assert "max incl. first solve: kinematic_car 1.2 ms, unicycle 20.4 ms;" in text
    assert "9.9e-06" not in text
    assert "| unicycle | 40 | 0.24 (0.10) | 0.04 | 0.28 | 0.38 | 1.64 | 91433 |" in text
    assert "| 200 | 168364 | +0.001 % | 2.95 |" in text
    assert "| kinematic_car | 11.3 MiB | 26.2 → 36.7 MiB |" in text
    assert "| kinematic_car | 61 | 420 (41) | 500 / 501 / 421 | 2.00 | 1.00 (50 %) | 0.25 (12 %) |" in text
    assert "| unicycle | n/a |" in text
    assert "| derive + generate ≤ 10 s per vehicle | kinematic_car 0.3 s, unicycle 0.3 s | yes |" in text
    assert "- machine: `nproc` = 2, CPU `Test CPU 9000`" in text and "- total benchmark wall time: 197 s" in text

    # nothing but the generated banner, headings, table rows and the run's facts
    assert re.fullmatch(r"<!-- generated by `make bench`: .* -->", lines[0]), lines[0]
    keys = "|".join(re.escape(k) for k in RUN_KEYS)
    prose = [ln for ln in lines[1:] if ln and not (ln.startswith("#") or ln.startswith("| ") or ln.startswith("|---")
                                                    or re.match(rf"- ({keys}): ", ln))]
    assert prose == []
    assert "bench/closed_loop/README.md" in text and "bench/README.md" in text   # the pointer to the analysis


def _folders() -> list:
    return sorted(p for p in BENCH.iterdir() if p.is_dir() and p.name != "__pycache__")


def test_committed_generated_files_are_tables_and_the_index_lists_every_file():
    """The committed bench/RESULTS.md has the rendered form too, every generated file says so in its
    first line and no hand-written one does, and bench/README.md names every Markdown file of
    bench/ (by its path inside bench/) and every topic folder."""
    lines = (BENCH / "RESULTS.md").read_text(encoding="utf-8").splitlines()
    keys = "|".join(re.escape(k) for k in RUN_KEYS)
    assert [ln for ln in lines[1:] if ln and not (ln.startswith("#") or ln.startswith("| ") or ln.startswith("|---")
                                                   or re.match(rf"- ({keys}): ", ln))] == []
    index = (BENCH / "README.md").read_text(encoding="utf-8")
    mds = sorted(p.relative_to(BENCH).as_posix() for p in BENCH.rglob("*.md"))
    assert {"RESULTS.md", "README.md", "closed_loop/README.md", "roa/README.md"} <= set(mds)
    for name in mds:
        assert name in index, f"bench/README.md does not list bench/{name}"
        first = (BENCH / name).read_text(encoding="utf-8").split("\n", 1)[0]
        assert first.startswith("<!-- generated by `") == Path(name).name.startswith("RESULTS"), name
    for folder in _folders():
        assert f"`{folder.name}/`" in index, f"bench/README.md has no row for bench/{folder.name}/"


def test_one_folder_per_topic():
    """The top of bench/ is the package, the index and the generated RESULTS.md; each topic folder
    (all but common/, the shared helpers) has its findings page README.md, and the index names
    each script of a folder by its file name or its module path (python -m bench.<topic>.<name>)."""
    top = sorted(p.name for p in BENCH.iterdir() if p.is_file())
    assert top == ["README.md", "RESULTS.md", "__init__.py", "__main__.py"], top
    index = (BENCH / "README.md").read_text(encoding="utf-8")
    folders = _folders()
    assert len(folders) >= 10
    for folder in folders:
        if folder.name != "common":
            assert (folder / "README.md").is_file(), f"bench/{folder.name}/ has no README.md"
        for script in sorted(folder.glob("*.py")):
            if script.name == "__init__.py":
                continue
            module = f"bench.{folder.name}.{script.stem}"
            assert script.name in index or module in index, f"bench/README.md does not name {module}"
