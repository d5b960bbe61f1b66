"""Progress on the command line (sims/progress.py): bars only on a terminal, nothing under --json.

The bar code path is driven into a StringIO (``bars=True``, or a stream that says it is a
terminal); the command line is run with stderr replaced by such a fake terminal and by a plain
pipe-like stream.
"""

import io
import sys

import pytest

from quadgen.sims import progress as prog
from quadgen.sims.cli import main


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_a_bar_counts_into_its_stream_and_messages_go_above_it():
    stream = io.StringIO()
    reporter = prog.Reporter(stream, bars=True, interval=0)  # redrawn at every update
    with prog.bar(reporter, 5, "vehicles here", "vehicles") as advance:
        advance(2)
        reporter("a message during the bar")
        advance()
        advance(2)
    text = stream.getvalue()
    assert "vehicles here" in text and "5/5" in text and "\r" in text
    assert "a message during the bar\n" in text


def test_without_a_terminal_there_are_lines_and_no_bar():
    stream = io.StringIO()  # isatty() is False: a pipe or a file
    reporter = prog.Reporter(stream)
    assert not reporter.bars
    reporter("lqr: closed loop")
    with prog.bar(reporter, 3, "lqr", "periods") as advance:
        for _ in range(3):
            advance()
    assert stream.getvalue() == "lqr: closed loop\n"


def test_a_terminal_gets_a_bar_where_tqdm_is_installed(monkeypatch):
    assert prog.Reporter(FakeTerminal()).bars
    monkeypatch.setitem(sys.modules, "tqdm", None)  # as if not installed: no bar, no error
    reporter = prog.Reporter(FakeTerminal())
    assert not reporter.bars
    with prog.bar(reporter, 2, "x", "it") as advance:
        advance()
    assert reporter.stream.getvalue() == ""


def test_quiet_says_nothing_even_on_a_terminal():
    reporter = prog.Reporter(FakeTerminal(), quiet=True)
    assert not reporter.bars
    reporter("a stage")
    with prog.stages(reporter, 2, "bench") as stage:
        stage("one")
        stage("two")
    assert reporter.stream.getvalue() == ""


def test_a_plain_callback_gets_the_messages_and_no_bar():
    seen = []
    with prog.bar(seen.append, 4, "x") as advance:
        advance(4)
    with prog.stages(seen.append, 2, "bench") as stage:
        stage("first")
        stage("second")
    assert seen == ["first", "second"]


def test_stages_count_the_stages_before_each_message():
    stream = io.StringIO()
    reporter = prog.Reporter(stream, bars=True, interval=0)
    with prog.stages(reporter, 3, "bench") as stage:
        stage("bench: one")
        stage("bench: two")
        stage("bench: three")
    text = stream.getvalue()
    assert all(f"bench: {n}\n" in text for n in ("one", "two", "three"))
    assert "2/3" in text and "3/3" not in text  # the last stage's end is the bar's end, erased


@pytest.mark.parametrize("as_json", [True, False])
def test_simulate_draws_a_bar_on_a_terminal_and_nothing_under_json(as_json, monkeypatch, capsys):
    terminal = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    argv = ["simulate", "lqr", "--duration", "0.3", "--no-figures"] + (["--json"] if as_json else [])
    assert main(argv) == 0
    err = terminal.getvalue()
    if as_json:
        assert err == ""
    else:
        assert "lqr: closed loop, unsaturated\n" in err
        # the bar of the 30 periods, drawn at its start (redrawn every 0.1 s) and erased at its end
        assert "lqr, unsaturated:   0%" in err and "0/30" in err and err.endswith("\r")
    assert capsys.readouterr().err == ""


def test_simulate_without_a_terminal_prints_lines_only(capsys):
    assert main(["simulate", "lqr", "--duration", "0.3", "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "lqr: closed loop, unsaturated\n" in err and "\r" not in err and "periods" not in err
    assert main(["simulate", "lqr", "--duration", "0.3", "--no-figures", "--json"]) == 0
    assert capsys.readouterr().err == ""
