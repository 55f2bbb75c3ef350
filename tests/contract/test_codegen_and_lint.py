"""The contract's generated code is fresh, and the .proto files pass buf's STANDARD lint."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import re
import shutil
import tomllib
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUF = REPO / "node_modules" / ".bin" / "buf"


def _load_gen_proto():
    spec = importlib.util.spec_from_file_location("gen_proto", REPO / "scripts" / "gen_proto.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


gen_proto = _load_gen_proto()


def _requirement(requirements: list[str], name: str) -> str:
    for req in requirements:
        if re.match(rf"{re.escape(name)}\s*[<>=!~]", req):
            return req
    raise AssertionError(f"{name} is not listed in pyproject.toml")


def test_pinned_versions_match_the_checked_in_gencode():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    runtime, dev = project["dependencies"], project["optional-dependencies"]["dev"]
    tools_pin = _requirement(dev, "grpcio-tools")
    pinned_tools = tools_pin.split("==", 1)[1].strip()
    installed_tools = importlib.metadata.version("grpcio-tools")
    assert installed_tools == pinned_tools, (
        f"grpcio-tools {installed_tools} is installed but pyproject pins {pinned_tools}; the gencode "
        "comparison needs the pinned generator: run scripts/install-test-deps.sh"
    )
    gencode = (REPO / "sdk" / "python" / "locar" / "v1" / "types_pb2.py").read_text()
    major, minor, patch = re.search(
        r"ValidateProtobufRuntimeVersion\(\s*_runtime_version.Domain.PUBLIC,\s*(\d+),\s*(\d+),\s*(\d+),", gencode
    ).groups()
    # protobuf's runtime check: runtime >= gencode version, same major.
    assert _requirement(runtime, "protobuf").replace(" ", "") == f"protobuf>={major}.{minor}.{patch},<{int(major) + 1}"
    grpc_gencode = (REPO / "sdk" / "python" / "locar" / "v1" / "localization_service_pb2_grpc.py").read_text()
    generated = re.search(r"GRPC_GENERATED_VERSION = '([0-9.]+)'", grpc_gencode).group(1)
    assert _requirement(runtime, "grpcio").replace(" ", "") == f"grpcio>={generated},<2"


def test_checked_in_code_matches_a_fresh_generation(tmp_path):
    problems = gen_proto.stale_files(REPO / "proto", REPO / "sdk" / "python", tmp_path / "fresh")
    assert problems == [], (
        "generated code under sdk/python/locar/v1 is out of date with proto/: run "
        "`python3 scripts/gen_proto.py` and commit the result\n" + "\n".join(problems)
    )


def test_staleness_check_reports_a_changed_proto(tmp_path):
    # Same check on a copy of proto/ with one field added: it must report the stale module.
    proto_copy = tmp_path / "proto"
    shutil.copytree(REPO / "proto", proto_copy)
    types = proto_copy / "locar" / "v1" / "types.proto"
    text = types.read_text()
    needle = "message Vec3 {\n"
    assert needle in text
    types.write_text(text.replace(needle, needle + "  double extra_component_m = 4;\n", 1))
    problems = gen_proto.stale_files(proto_copy, REPO / "sdk" / "python", tmp_path / "fresh")
    assert "stale: locar/v1/types_pb2.py" in problems
    assert "stale: locar/v1/types_pb2.pyi" in problems
    # Modules that do not depend on Vec3's layout stay identical.
    assert not any("envelope_pb2.py" in p for p in problems)


def test_staleness_check_reports_a_new_proto_file(tmp_path):
    proto_copy = tmp_path / "proto"
    shutil.copytree(REPO / "proto", proto_copy)
    (proto_copy / "locar" / "v1" / "extra.proto").write_text(
        'syntax = "proto3";\npackage locar.v1;\nmessage ExtraThing {\n  double value_m = 1;\n}\n'
    )
    problems = gen_proto.stale_files(proto_copy, REPO / "sdk" / "python", tmp_path / "fresh")
    assert "missing: locar/v1/extra_pb2.py" in problems


def _buf_lint(target: Path) -> subprocess.CompletedProcess:
    if not BUF.exists():
        pytest.fail(
            "buf is not installed (node_modules/.bin/buf missing): run scripts/install-test-deps.sh "
            "(it runs `npm ci`, which installs the pinned @bufbuild/buf from package-lock.json)"
        )
    return subprocess.run(
        ["npx", "--no-install", "buf", "lint", str(target)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_buf_lint_standard_is_clean():
    result = _buf_lint(REPO)
    assert result.returncode == 0, f"buf lint found problems:\n{result.stdout}{result.stderr}"


def test_buf_lint_catches_a_violation(tmp_path):
    # Proves the lint test can fail: an enum without an _UNSPECIFIED zero value.
    shutil.copy(REPO / "buf.yaml", tmp_path / "buf.yaml")
    shutil.copytree(REPO / "proto", tmp_path / "proto")
    bad = tmp_path / "proto" / "locar" / "v1" / "bad.proto"
    bad.write_text('syntax = "proto3";\npackage locar.v1;\nenum Colour {\n  RED = 0;\n}\n')
    result = _buf_lint(tmp_path)
    assert result.returncode != 0
    assert "ENUM_ZERO_VALUE_SUFFIX" in result.stdout + result.stderr or "UNSPECIFIED" in result.stdout
