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
