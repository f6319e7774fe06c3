"""``warn.ignoring``: a warning stays silenced while any thread's block is open, even when the
blocks overlap, and is back once the last one closes."""

import threading
import warnings

import pytest

from melange_cli.warn import ignoring


class Noise(UserWarning):
    pass


def _overlapping(block) -> list[str]:
    """Thread A opens its block, B opens its own, A closes, B warns, B closes; what B saw."""
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = []

    def a():
        with block():
            a_in.set()
            b_in.wait(5)
        a_out.set()

    def b():
        a_in.wait(5)
        with block():
            b_in.set()
            a_out.wait(5)
            try:
                warnings.warn("noise", Noise, stacklevel=1)
                seen.append("silenced")
            except Noise:
                seen.append("raised")

    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    return seen


def _catch_and_ignore():
    cm = warnings.catch_warnings()

    class Block:
        def __enter__(self):
            cm.__enter__()
            warnings.simplefilter("ignore", Noise)

        def __exit__(self, *exc):
            return cm.__exit__(*exc)

    return Block()


def test_overlapping_blocks_in_two_threads_keep_the_warning_silenced():
    with warnings.catch_warnings():  # the stdlib's way: A's exit drops B's filter (and B's
        warnings.simplefilter("error")  # exit then leaves A's behind)
        assert _overlapping(_catch_and_ignore) == ["raised"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _overlapping(lambda: ignoring(Noise)) == ["silenced"]
        with pytest.raises(Noise):  # and the filter is gone once both blocks closed
            warnings.warn("noise", Noise, stacklevel=1)


def test_a_message_prefix_silences_only_that_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with ignoring(Noise, "You will likely lose"):
            warnings.warn("You will likely lose important projection information", Noise, stacklevel=1)
            with pytest.raises(Noise, match="another"):
                warnings.warn("another noise", Noise, stacklevel=1)
        with pytest.raises(Noise):
            warnings.warn("You will likely lose important projection information", Noise, stacklevel=1)
