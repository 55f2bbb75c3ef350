import subprocess
import sys

from locar.cli.main import COMMANDS, main


def test_version_flag(capsys):
    try:
        main(["--version"])
    except SystemExit as exit_:
        assert exit_.code == 0
    assert "locar" in capsys.readouterr().out


def test_help_is_instant_and_imports_nothing_heavy():
    # `locar --help` must not import numba, grpc, cv2 or matplotlib (lazy imports).
    code = (
        "import sys; from locar.cli.main import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('numba', 'grpc', 'cv2', 'matplotlib', 'scipy') if m in sys.modules]\n"
        "print('HEAVY=' + ','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "HEAVY="


def test_every_registered_command_has_add_arguments_and_run():
    from importlib import import_module

    for name, (module, _help) in COMMANDS.items():
        mod = import_module(module)
        assert callable(mod.add_arguments), name
        assert callable(mod.run), name


def _parsers():
    """(prog, parser) of ``locar`` and of every subcommand and sub-subcommand, built as ``main`` builds them."""
    import argparse
    from importlib import import_module

    from locar.cli.main import build_parser

    todo = [("locar", build_parser(), False)]
    for name, (module, help_text) in COMMANDS.items():
        parser = argparse.ArgumentParser(prog=f"locar {name}", description=help_text)
        import_module(module).add_arguments(parser)
        todo.append((f"locar {name}", parser, True))
    while todo:
        prog, parser, walk = todo.pop(0)
        yield prog, parser
        for action in parser._actions:
            if walk and isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                for sub_name, sub in action.choices.items():
                    assert helps.get(sub_name), f"{prog} {sub_name}: no help text"
                    todo.append((f"{prog} {sub_name}", sub, True))


def test_every_option_has_a_help_text_that_states_its_default():
    """`locar CMD --help` explains every option; one with a default says which (found by a new-user
    walkthrough: `--method {locar,independent}` alone told nothing)."""
    import argparse

    def has_default(value) -> bool:
        return not (value is None or value is False or value is argparse.SUPPRESS or value == "" or value == [])

    checked = 0
    for prog, parser in _parsers():
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            name = "/".join(action.option_strings) or action.dest
            assert action.help and action.help.strip(), f"{prog} {name}: no help text"
            if has_default(action.default):
                said = action.help.replace("%(default)s", "")
                assert "default" in said.lower(), f"{prog} {name}: help does not state the default {action.default!r}"
            checked += 1
        parser.format_help()  # every %(...)s in the help texts expands
    assert checked > 100


# -- errors end in one line on stderr, exit 1 (usage errors: 2), never a traceback ---------------------

import sqlite3
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
from cli_helpers import assert_error_line, run_cli  # noqa: E402

SCENARIO = str(REPO / "scenarios" / "collab-1user-1tags.toml")


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> str:
    """20 s of the one-user scenario, with ground truth."""
    out = tmp_path_factory.mktemp("cli-errors") / "rec"
    assert main(["simulate", SCENARIO, "--out", str(out), "--duration", "20", "--seed", "1"]) == 0
    return str(out)


@pytest.fixture
def blocker(tmp_path) -> Path:
    """A regular file: ``blocker / "sub"`` can be neither a file nor a directory (like /proc/x)."""
    path = tmp_path / "blocker"
    path.write_text("not a directory\n")
    return path


_EVAL = ["eval", SCENARIO, "--duration", "5", "--methods", "vio-only"]


@pytest.mark.parametrize("argv, option, path", [  # BAD: under a regular file (like /proc/x); DIR: a directory
    (["simulate", SCENARIO, "--out", "BAD", "--duration", "1"], "--out", "BAD"),
    (_EVAL + ["--json", "DIR"], "--json", "DIR"),
    (_EVAL + ["--report", "BAD"], "--report", "BAD"),
    (_EVAL + ["--tum", "BAD"], "--tum", "BAD"),
    (["demo", "--duration", "5", "--methods", "vio-only", "--out", "FILE"], "--out", "FILE"),
    (["fit-range-model", "REC", "--out", "BAD/fit.toml"], "--out", "BAD/fit.toml"),
    (["fit-range-model", "REC", "--json", "BAD/fit.json"], "--json", "BAD/fit.json"),
    (["calibrate", "REC", "--with-groundtruth", "--out", "DIR"], "--out", "DIR"),
    (["calibrate", "REC", "--with-groundtruth", "--json", "BAD/cal.json"], "--json", "BAD/cal.json"),
    (["device", "ranges", "replay:REC#u1", "--duration", "0.5", "--record", "BAD"], "--record", "BAD"),
], ids=lambda v: v[0] if isinstance(v, list) else None)
def test_unwritable_output_paths_are_one_line_errors(argv, option, path, tmp_path, blocker, recording, capsys):
    def fill(text: str) -> str:
        return (text.replace("REC", recording).replace("BAD", str(blocker / "sub"))
                .replace("FILE", str(blocker)).replace("DIR", str(tmp_path)))

    code, err = run_cli([fill(a) for a in argv], capsys)
    assert_error_line(code, err, f"{option} {fill(path)}")
    assert blocker.read_text() == "not a directory\n"  # the checks leave the paths as they were
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


def test_an_os_error_the_command_did_not_expect_is_one_line(monkeypatch, capsys):
    import locar.cli.convert

    def run(args):
        raise PermissionError(13, "Permission denied", "/somewhere/file")

    monkeypatch.setattr(locar.cli.convert, "run", run)
    code, err = run_cli(["convert", "a", "b"], capsys)
    assert_error_line(code, err, "/somewhere/file: Permission denied")


def test_missing_tls_ca_of_round_command(tmp_path, capsys):
    missing = str(tmp_path / "missing-ca.pem")
    code, err = run_cli(["groundtruth", "round", "status", "--server", "127.0.0.1:1", "--team", "a", "--token", "b",
                         "--tls-ca", missing, "--round-id", "r"], capsys)
    assert_error_line(code, err, "--tls-ca", missing)


@pytest.mark.parametrize("argv", [
    ["simulate", SCENARIO, "--out", "OUT", "--duration", "1", "--seed", "-1"],
    ["eval", SCENARIO, "--duration", "5", "--methods", "vio-only", "--seed", "-1"],
    ["demo", "--duration", "5", "--methods", "vio-only", "--out", "OUT", "--seed", "-1"],
    ["eval", SCENARIO, "--duration", "5", "--methods", "vio-only", "--workers", "0"],
    ["demo", "--duration", "5", "--methods", "vio-only", "--out", "OUT", "--workers", "-2"],
])
def test_negative_seeds_and_worker_counts_below_one_are_usage_errors(argv, tmp_path, capsys):
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    option = "--seed" if "--seed" in argv else "--workers"
    code, err = run_cli(argv, capsys)
    assert_error_line(code, err, f"argument {option}", expected=2)
    assert not (tmp_path / "out").exists()


def test_negative_filter_seeds_are_refused(capsys):
    code, err = run_cli(["eval", SCENARIO, "--duration", "5", "--methods", "vio-only", "--filter-seeds", "1,-2"], capsys)
    assert_error_line(code, err, "--filter-seeds", "-2")


@pytest.mark.parametrize("value", ["inf", "1e300", "nan", "86401"])
def test_durations_must_be_finite_and_at_most_a_day(value, tmp_path, capsys):
    for argv in (["simulate", SCENARIO, "--out", str(tmp_path / "o"), "--duration", value],
                 ["eval", SCENARIO, "--methods", "vio-only", "--duration", value],
                 ["bench", "--users", "2", "--no-heap", "--duration", value]):
        code, err = run_cli(argv, capsys)
        assert_error_line(code, err, "--duration", "86400")


def test_a_file_that_is_not_a_groundtruth_database(tmp_path, capsys):
    text = tmp_path / "passwd"
    text.write_text("root:x:0:0:root:/root:/bin/bash\n" * 50)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    conn.close()
    for db in (text, other):
        code, err = run_cli(["groundtruth", "export", "--db", str(db), "--out", str(tmp_path / "out")], capsys)
        assert_error_line(code, err, str(db), "not a ground-truth database")


@pytest.mark.parametrize("error", [FileNotFoundError(2, "No such file or directory"), RuntimeError("No Bluetooth adapters found.")])
def test_ble_ranges_without_an_adapter(error, monkeypatch, capsys):
    import locar.driver.ble

    async def no_adapter(*args, **kwargs):
        raise error

    monkeypatch.setattr(locar.driver.ble, "scan_boards", no_adapter)
    for argv in (["device", "ranges", "DW1234", "--backend", "ble", "--duration", "1"],
                 ["device", "ranges", "ble:DW1234", "--duration", "1"]):
        code, err = run_cli(argv, capsys)
        assert_error_line(code, err, "DW1234", "BLE scan unavailable")
