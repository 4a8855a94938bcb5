"""Partial files: a killed writer leaves none behind, and leftovers of dead writers are swept, never a live one's."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest

from tsmsim import Events
from tsmsim.io import read_events, write_events
from tsmsim.io._atomic import TEMP_SUFFIX, AtomicTarget

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals and process ids")

# Writes 1000-event chunks into argv[1] until stopped; says "writing" once the temporary file exists.
# argv[2]: "handlers" to call cleanup_on_signals() first; "swallow" too, then wait in code that drops
# every exception (as Python drops those raised in weakref callbacks and __del__ methods, where a signal
# handler may happen to run); "wait" to finish when stdin gets a line; "plain" for none of these.
WRITER = """
import sys
import time
import numpy as np
from tsmsim import Events
from tsmsim.io import EventFileWriter, cleanup_on_signals

if sys.argv[2] in ("handlers", "swallow"):
    cleanup_on_signals()
rng = np.random.default_rng(0)
with EventFileWriter(sys.argv[1], width=64, height=48) as writer:
    for i in range(10**9):
        n = 1000
        writer.append(Events(rng.integers(0, 64, n), rng.integers(0, 48, n),
                             i + np.sort(rng.uniform(0.0, 1.0, n)), rng.choice([-1, 1], n), width=64, height=48))
        if i == 0:
            print("writing", flush=True)
            if sys.argv[2] == "wait":
                sys.stdin.readline()
                break
            while sys.argv[2] == "swallow":
                try:
                    time.sleep(1.0)
                except BaseException:
                    pass
"""


def start_writer(path, mode: str) -> subprocess.Popen:
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(path), mode], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = child.stdout.readline()
    assert line == "writing\n", child.stderr.read()
    return child


def partials(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(TEMP_SUFFIX))


def test_the_temporary_name_says_which_process_writes_it(tmp_path):
    target = AtomicTarget(tmp_path / "run.h5")
    assert re.fullmatch(rf"\.run\.h5\.[0-9a-f]{{8}}-{os.getpid()}\.[0-9a-f]{{8}}\.partial", target.temp.name)
    target.discard()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_write_leaves_no_partial_file(tmp_path, signum):
    out = tmp_path / "run.h5"
    child = start_writer(out, "handlers")
    assert len(partials(tmp_path)) == 1
    child.send_signal(signum)
    assert child.wait(timeout=60) == 128 + signum
    assert list(tmp_path.iterdir()) == []


def test_the_handler_ends_the_process_even_where_exceptions_are_dropped(tmp_path):
    child = start_writer(tmp_path / "run.h5", "swallow")
    child.send_signal(signal.SIGTERM)
    try:
        assert child.wait(timeout=60) == 128 + signal.SIGTERM
    finally:
        child.kill()
    assert list(tmp_path.iterdir()) == []


def test_without_the_handlers_sigterm_leaves_the_partial_file(tmp_path):
    # What cleanup_on_signals() is for: Python's default action on SIGTERM runs no cleanup at all.
    child = start_writer(tmp_path / "run.h5", "plain")
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=60) == -signal.SIGTERM
    assert len(partials(tmp_path)) == 1


def test_the_next_writer_sweeps_the_partial_of_a_killed_one(tmp_path):
    out = tmp_path / "run.h5"
    other = tmp_path / "other.h5"
    killed = [start_writer(path, "handlers") for path in (out, other)]
    for child in killed:
        child.kill()  # SIGKILL: no handler runs
        child.wait(timeout=60)
    assert len(partials(tmp_path)) == 2
    events = Events([1], [2], [0.5], [1], width=64, height=48)
    write_events(out, events)
    left = partials(tmp_path)
    assert len(left) == 1 and left[0].startswith(".other.h5.")  # another path's leftover waits for its writer
    assert len(read_events(out)) == 1


def test_a_live_writer_of_the_same_path_is_left_alone(tmp_path):
    out = tmp_path / "run.h5"
    child = start_writer(out, "wait")
    theirs = partials(tmp_path)
    write_events(out, Events([1], [2], [0.5], [1], width=64, height=48))
    assert partials(tmp_path) == theirs  # not swept: its writer still runs
    assert len(read_events(out)) == 1
    child.stdin.write("finish\n")
    child.stdin.close()
    assert child.wait(timeout=60) == 0, child.stderr.read()
    assert partials(tmp_path) == []
    assert len(read_events(out)) == 1000  # the last to commit wins


def test_a_forked_child_on_sigterm_deletes_only_its_own_partial_files(tmp_path):
    # multiprocessing's Pool.terminate() sends SIGTERM to forked workers, which inherit the registry.
    from tsmsim.io._atomic import remove_live_partials

    parents = AtomicTarget(tmp_path / "parent.h5")
    parents.temp.write_bytes(b"in progress")
    pid = os.fork()
    if pid == 0:  # the child: a file of its own, then what its SIGTERM handler does
        code = 1
        try:
            childs = AtomicTarget(tmp_path / "child.h5")
            childs.temp.write_bytes(b"child")
            remove_live_partials()
            code = 0 if not childs.temp.exists() else 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert partials(tmp_path) == [parents.temp.name]
    parents.discard()
