"""The ``machine`` key of result JSON: which CPU and numeric libraries computed a result."""

import json
import platform
from pathlib import Path

import numpy as np

from locar.cli.main import main
from locar.machine import cpu_model, describe_machine, machine_info

REFERENCE = Path(__file__).resolve().parents[1] / "scenarios" / "paper-3floor-5users.toml"


def test_cpu_model_is_read_from_cpuinfo(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 9R14\nflags\t\t: fpu\n"
                       "processor\t: 1\nmodel name\t: AMD EPYC 9R14\n")
    assert cpu_model(cpuinfo) == "AMD EPYC 9R14"


def test_cpu_model_without_cpuinfo_falls_back_to_the_platform(tmp_path):
    no_model = tmp_path / "cpuinfo"
    no_model.write_text("processor\t: 0\nHardware\t: some board\n")  # an ARM board's cpuinfo has no model name
    for path in (tmp_path / "missing", no_model):
        assert cpu_model(path) == (platform.processor() or platform.machine())


def test_machine_info_names_the_numeric_libraries_and_is_a_fresh_dict_each_time():
    info = machine_info()
    assert info["numpy"] == np.__version__
    assert info["cores"] is None or info["cores"] >= 1
    assert info["numpy_simd"] is None or all(isinstance(f, str) for f in info["numpy_simd"])
    json.dumps(info)  # serializable as it is
    info["cpu"] = "changed"
    if info["numpy_simd"] is not None:
        info["numpy_simd"].append("changed")
    again = machine_info()
    assert again["cpu"] != "changed" and "changed" not in (again["numpy_simd"] or [])


def test_eval_and_filter_seed_json_say_which_machine(tmp_path, capsys):
    single, seeds = tmp_path / "single.json", tmp_path / "seeds.json"
    assert main(["eval", str(REFERENCE), "--methods", "vio-only", "--duration", "10", "--json", str(single)]) == 0
    assert main(["eval", str(REFERENCE), "--methods", "vio-only", "--duration", "10", "--filter-seeds", "1,2",
                 "--json", str(seeds)]) == 0
    capsys.readouterr()
    for path in (single, seeds):
        assert json.loads(path.read_text())["machine"] == machine_info()


def test_bench_json_says_which_machine(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--users", "2", "--duration", "4", "--no-heap", "--json", str(out)]) == 0
    capsys.readouterr()
    assert json.loads(out.read_text())["machine"] == machine_info()


def test_describe_machine_is_one_line_and_leaves_out_what_is_unknown():
    info = {"cpu": "", "arch": "aarch64", "cores": 4, "numpy": "2.1.0", "numpy_simd": None, "numba": None,
            "libc": None, "python": "3.12.1"}
    assert describe_machine(info) == "unknown CPU (aarch64, 4 cores); numpy 2.1.0; Python 3.12.1"
    info.update(cpu="AMD EPYC", arch="x86_64", numpy_simd=["X86_V3", "X86_V4"], numba="0.60.0", libc="glibc 2.36")
    assert describe_machine(info) == ("AMD EPYC (x86_64, 4 cores); numpy 2.1.0 with X86_V3, X86_V4; numba 0.60.0; "
                                      "glibc 2.36; Python 3.12.1")
    assert "\n" not in describe_machine()
