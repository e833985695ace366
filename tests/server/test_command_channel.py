"""The loop's command channel: whole commands only, and the loop never waits for the sender."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from server.loop import CommandReader, frame_command


@pytest.fixture
def pipe():
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


def test_small_commands_arrive_whole_and_in_order(pipe) -> None:
    r, w = pipe
    reader = CommandReader(r)
    assert reader.poll() == []  # nothing there: returns at once
    os.write(w, frame_command(("start", 3)) + frame_command(("stop",)))
    assert reader.poll() == [("start", 3), ("stop",)]
    assert reader.pending_bytes == 0


def test_a_half_written_command_does_not_block_and_completes_later(pipe) -> None:
    """The sender stops half-way through a frame: ``poll`` returns nothing (it does not
    wait for the rest, which ``Connection.recv`` would), then the whole command once the
    rest arrives."""
    r, w = pipe
    reader = CommandReader(r)
    data = frame_command(("gains", {"lam": 1.5}))
    os.write(w, data[:5])  # not even the whole header
    assert reader.poll() == []
    os.write(w, data[5:-3])
    assert reader.poll() == []
    assert reader.pending_bytes == len(data) - 3
    os.write(w, data[-3:])
    assert reader.poll() == [("gains", {"lam": 1.5})]


def test_a_command_larger_than_the_pipe_is_assembled_across_cycles(pipe) -> None:
    """A 1.6 MB trajectory (more than the 64 KiB pipe holds) written by a thread: each
    ``poll`` takes at most ``max_bytes``, and the command comes out intact."""
    r, w = pipe
    reader = CommandReader(r, max_bytes=128 * 1024)
    big = np.random.default_rng(0).normal(size=(200_000,))
    data = frame_command(("trajectory", 7, big))
    assert len(data) > 1_000_000

    def send() -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(w, view) :]

    t = threading.Thread(target=send)
    t.start()
    got: list = []
    polls = 0
    while not got:
        before = reader.pending_bytes
        got = reader.poll()
        polls += 1
        assert got or reader.pending_bytes - before <= 128 * 1024  # bounded work per cycle
    t.join(5)
    assert polls >= len(data) // (128 * 1024)
    (msg,) = got
    assert msg[0] == "trajectory" and msg[1] == 7
    np.testing.assert_array_equal(msg[2], big)


def test_closed_sender_is_reported(pipe) -> None:
    r, w = pipe
    reader = CommandReader(r)
    os.write(w, frame_command(("stop",)))
    os.close(w)
    assert reader.poll() == [("stop",)]
    with pytest.raises(EOFError, match="closed the command pipe"):
        reader.poll()
