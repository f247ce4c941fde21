"""The tuner's progress line (issue 37, item 5): tune_weights reports where it is to a callback
(study.tuning.Progress: the trial build, generation k of n, validation, the best contraction so
far, the budget's seconds left), and nhmpc-gen shows it as one line on a terminal (stderr)
only, like nhmpc-sim's: nothing when stderr is not a terminal.

Real tuning on a Dask LocalCluster: the unicycle without weights, the cheapest of
tests/test_tuning.py (about 25 s uncut on this 2-core machine); the command-line runs use
--tune-budget 0.001 (cut after the first trial, a few seconds)."""
from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
import threading
from pathlib import Path

import pytest

from nhmpc_codegen.cli import progress_text
from nhmpc_codegen.study.tuning import GENERATIONS, Progress
from test_tuning import _env, without_weights

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_progress_text',
    'test_nhmpc_gen_shows_the_line_on_a_terminal_only',
)

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def test_the_callback_follows_a_real_tuning(tmp_path, monkeypatch):
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    from nhmpc_codegen.study.tuning import tune_weights
    monkeypatch.setenv("NHMPC_CACHE_DIR", str(tmp_path / "cache"))
    spec = load_spec(without_weights(ROOT / "examples" / "unicycle.yaml", tmp_path / "u.yaml"))
    events: list = []
    t = tune_weights(spec, derive(spec).cost, budget=900, progress=False,
                     on_progress=events.append)
    assert not t.cut and t.validated and t.wider == 0, t
    assert all(isinstance(e, Progress) for e in events)
    assert events[0] == Progress("build", 0, 1, None, events[0].seconds_left)
    assert 890 < events[0].seconds_left <= 900
    search = [e for e in events if e.stage == "search"]
    assert [e.done for e in search] == list(range(GENERATIONS + 2))   # the prior's trial, then 5
    assert all(e.total == GENERATIONS + 1 for e in search)
    best = [e.best for e in search]
    assert all(0.0 < b < 1.0 for b in best), best          # every sample contracts
    assert all(b1 <= b0 for b0, b1 in zip(best, best[1:])), best   # the best so far
    assert t.worst_contraction >= best[-1] - 1e-12        # the chosen is no better than the best
    validation = [e for e in events if e.stage == "validation"]
    assert validation and [e.done for e in validation] == list(range(1, len(validation) + 1))
    assert validation[-1].best == pytest.approx(t.worst_contraction, rel=1e-12)
    assert events[-1] is validation[-1] and t.validations == len(validation)
    left = [e.seconds_left for e in events]
    assert all(b <= a for a, b in zip(left, left[1:])), left
    assert left[-1] == pytest.approx(900 - t.seconds, abs=2.0)
    # and nothing is reported for a cached result
    again: list = []
    hit = tune_weights(spec, derive(spec).cost, budget=900, progress=False,
                       on_progress=again.append)
    assert hit.cached and again == []


def test_progress_text():
    assert progress_text(Progress("build", 0, 1, None, 119.6)) == (
        "tuning weights: building the trial controller, 120 s left")
    assert progress_text(Progress("search", 2, 5, 0.93149, 81.2)) == (
        "tuning weights: generation 2 of 5, best contraction 0.931 per step, 81 s left")
    assert progress_text(Progress("validation", 1, 5, 0.635, 40.0)) == (
        "tuning weights: validated 1 of 5 candidates, best contraction 0.635 per step, 40 s left")
    assert progress_text(Progress("wider", 1, None, 0.99, 0.0)) == (
        "tuning weights: wider search, 1 candidate, best contraction 0.990 per step, 0 s left")


def _gen(spec: Path, out: Path, cache: Path, stderr_tty: bool):
    """nhmpc-gen with a cut tuning; (returncode, stdout, what reached stderr)."""
    cmd = [str(BIN / "nhmpc-gen"), str(spec), "-o", str(out), "--tune-budget", "0.001"]
    if not stderr_tty:
        r = subprocess.run(cmd, capture_output=True, text=True, env=_env(cache), timeout=600)
        return r.returncode, r.stdout, r.stderr
    master, slave = pty.openpty()
    # a terminal of 24 x 160 (a new pty has 0 columns: tqdm would cut its line to nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))
    chunks: list = []

    def read():
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:             # EIO: the child closed the terminal
                return
            if not data:
                return
            chunks.append(data)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL,
                         env=_env(cache))
    os.close(slave)
    stdout, _ = p.communicate(timeout=600)
    reader.join(timeout=10)
    os.close(master)
    return p.returncode, stdout.decode(), b"".join(chunks).decode(errors="replace")


def test_nhmpc_gen_shows_the_line_on_a_terminal_only(tmp_path):
    spec = without_weights(ROOT / "examples" / "unicycle.yaml", tmp_path / "u.yaml")
    rc, stdout, tty = _gen(spec, tmp_path / "a", tmp_path / "cache_a", stderr_tty=True)
    assert rc == 0, stdout + tty
    assert "tuning weights: building the trial controller, " in tty, tty
    assert "tuning weights: generation 0 of 5, best contraction 0." in tty, tty
    assert " s left" in tty and "Traceback" not in tty
    assert "tuning weights:" not in stdout                  # the result lines stay as they were
    assert "cut by --tune-budget 0.001 after the first trial" in stdout, stdout
    # stderr a pipe (a log, CI): the same run prints no progress at all
    rc, stdout, stderr = _gen(spec, tmp_path / "b", tmp_path / "cache_b", stderr_tty=False)
    assert rc == 0, stdout + stderr
    assert stderr == "", stderr
    assert "cut by --tune-budget 0.001 after the first trial" in stdout, stdout
