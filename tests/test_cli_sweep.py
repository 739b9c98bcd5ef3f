"""Every subcommand of both CLIs, taken from their argparse parsers: ``--help`` works,
an unknown option is a usage error, and obviously bad files (missing, a directory,
empty, random bytes) end in a non-zero status and a clear last line on stderr --
never a traceback, never the internal-error status. In-process, bounded: commands
that start long-running things are checked for argument validation only."""

from __future__ import annotations

import argparse
import random
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from hrc.cli import human, robot
from hrc.cli.common import EXIT_INTERNAL

Main = Callable[[Sequence[str] | None], int]

#: Destinations that name a file the command writes: given a fresh path, not a bad one.
OUTPUTS = frozenset({"output", "out", "o", "json", "work"})
#: Optional options that name a file the command reads: given the bad file too.
OPTIONAL_INPUTS = frozenset({"config", "key", "capture", "script", "grammar"})
#: First words of subcommands that run until stopped (or for minutes) when their
#: arguments are good: only their argument validation is swept.
LONG_RUNNING = frozenset(
    {"run", "demo", "sim-glove", "sim-arm", "soak", "bench", "listen", "explain", "record", "fuzz"}
)


def subcommands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from subcommands(sp, (*path, name))
            return
    yield path, parser


CLIS: list[tuple[str, Main, argparse.ArgumentParser]] = [
    ("hrc-human", human.main, human.build_parser()),
    ("hrc-robot", robot.main, robot.build_parser()),
]
ALL = [(prog, main, path, sp) for prog, main, p in CLIS for path, sp in subcommands(p)]
IDS = [f"{prog} {' '.join(path)}" for prog, _, path, _ in ALL]


def call(main: Main, argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_sweep_sees_every_subcommand() -> None:
    names = set(IDS)
    assert {"hrc-human decode-glove", "hrc-human check-config", "hrc-robot decode-udp"} <= names
    assert {"hrc-robot capture-to-mcap", "hrc-robot bench servo", "hrc-robot fuzz"} <= names
    assert len(ALL) >= 40


@pytest.mark.parametrize(("prog", "main", "path", "sp"), ALL, ids=IDS)
def test_help_works(
    prog: str,
    main: Main,
    path: tuple[str, ...],
    sp: argparse.ArgumentParser,
    capsys: pytest.CaptureFixture[str],
) -> None:
    rc, out, err = call(main, [*path, "--help"], capsys)
    assert (rc, err) == (0, "")
    assert out.startswith(f"usage: {prog} {' '.join(path)}")


@pytest.mark.parametrize(("prog", "main", "path", "sp"), ALL, ids=IDS)
def test_an_unknown_option_is_a_usage_error(
    prog: str,
    main: Main,
    path: tuple[str, ...],
    sp: argparse.ArgumentParser,
    capsys: pytest.CaptureFixture[str],
) -> None:
    rc, out, err = call(main, [*path, "--no-such-option"], capsys)
    assert rc == 2 and out == "" and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    # The subcommand's parser, or the top one ("unrecognized arguments") when the
    # subcommand needs nothing else: either way a usage line, and nothing ran.
    assert last.startswith(prog) and ": error: " in last, last


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    (d / "a-directory").mkdir()
    (d / "empty").write_bytes(b"")
    (d / "random").write_bytes(random.Random(15).randbytes(512))
    return {
        "missing": d / "missing",
        "directory": d / "a-directory",
        "empty": d / "empty",
        "random": d / "random",
    }


def _required(sp: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in sp._actions
        if (a.required or not a.option_strings) and not isinstance(a, argparse._HelpAction)
    ]


def _file_inputs(sp: argparse.ArgumentParser) -> list[argparse.Action] | None:
    """The arguments to give a bad file, or None if the command takes no file input
    (or needs an argument a file cannot stand for: a choice, a number, a name)."""
    req = _required(sp)
    inputs = [a for a in req if a.dest not in OUTPUTS]
    if any(a.type is not None or a.choices for a in inputs):
        return None
    optional = [
        a
        for a in sp._actions
        if a.option_strings and not a.required and a.dest in OPTIONAL_INPUTS and a.type is None
    ]
    return inputs + optional if inputs or optional else None


FILE_TAKERS = [
    (prog, main, path, sp)
    for prog, main, path, sp in ALL
    if path[0] not in LONG_RUNNING and _file_inputs(sp) is not None
]
FILE_IDS = [f"{prog} {' '.join(path)}" for prog, _, path, _ in FILE_TAKERS]


def test_the_file_sweep_covers_the_decoders_and_loaders() -> None:
    names = set(FILE_IDS)
    for want in (
        "hrc-human decode-glove",
        "hrc-human check-config",
        "hrc-human status",
        "hrc-robot decode-udp",
        "hrc-robot capture-to-mcap",
        "hrc-robot check-config",
        "hrc-robot gep-parse",
        "hrc-robot plan",
    ):
        assert want in names


@pytest.mark.parametrize("kind", ["missing", "directory", "empty", "random"])
@pytest.mark.parametrize(("prog", "main", "path", "sp"), FILE_TAKERS, ids=FILE_IDS)
def test_bad_files_end_in_one_clear_line(
    prog: str,
    main: Main,
    path: tuple[str, ...],
    sp: argparse.ArgumentParser,
    kind: str,
    bad_files: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    bad = str(bad_files[kind])
    argv = list(path)
    inputs = _file_inputs(sp) or []
    for a in _required(sp):
        value = str(tmp_path / f"out-{a.dest}") if a.dest in OUTPUTS else bad
        argv += [a.option_strings[0], value] if a.option_strings else [value]
    for a in inputs:
        if a.option_strings and not a.required:
            argv += [a.option_strings[0], bad]
    rc, _, err = call(main, argv, capsys)
    assert "Traceback" not in err, err
    assert rc not in (0, EXIT_INTERNAL), (rc, err)
    lines = err.strip().splitlines()
    assert lines and lines[-1].startswith(prog), err
    assert len(lines) <= 8, err  # a usage message at most, never a dump
