"""Running ``locar`` in-process in tests and checking its one-line errors (tests/test_cli.py and
tests/server/test_localization_cli.py share these)."""

from __future__ import annotations


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    """(exit code, stderr) of ``locar ARGV`` run in-process; argparse's SystemExit gives its code."""
    from locar.cli.main import main

    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    return code, capsys.readouterr().err


def assert_error_line(code: int, err: str, *needles: str, expected: int = 1) -> None:
    """Exit ``expected``, no traceback, and the message (the last line; usage errors print the usage
    first) names every one of ``needles``; an exit-1 error is the only line on stderr."""
    assert code == expected, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    if expected == 1:
        assert len(lines) == 1, err
    assert lines[-1].startswith("locar ") and "error: " in lines[-1], err
    for needle in needles:
        assert needle in lines[-1], (needle, err)
