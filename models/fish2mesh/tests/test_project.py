"""The Python project (`pyproject.toml` at the repository root): its commands resolve to the
tools' `main()`, its dependencies are pinned, and the standalone peer scripts' own
requirement files pin the same versions of what they share with it."""
from __future__ import annotations

import glob
import importlib
import importlib.metadata
import os
import re
import tomllib

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
PROJECT = tomllib.load(open(os.path.join(ROOT, "pyproject.toml"), "rb"))["project"]
PIN = re.compile(r"^([A-Za-z0-9_.-]+)==([^\s;#]+)$")


def pins() -> dict[str, str]:
    reqs = PROJECT["dependencies"] + [r for extra in PROJECT["optional-dependencies"].values() for r in extra]
    out = {}
    for r in reqs:
        m = PIN.match(r.strip())
        assert m, f"pyproject.toml: `{r}`: expected an exact pin `name==version`"
        out[m.group(1).lower()] = m.group(2)
    return out


@pytest.mark.parametrize("name", sorted(PROJECT["scripts"]))
def test_each_command_is_a_tool_main(name, capsys):
    module, attr = PROJECT["scripts"][name].split(":")
    main = getattr(importlib.import_module(module), attr)
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_the_installed_commands_are_the_projects():
    # where the project is installed (`pip install -e '.[test]'`, as .ci/run does)
    try:
        dist = importlib.metadata.distribution(PROJECT["name"])
    except importlib.metadata.PackageNotFoundError:
        pytest.skip(f"{PROJECT['name']} is not installed in this environment (models/README.md)")
    got = {e.name: e.value for e in dist.entry_points if e.group == "console_scripts"}
    assert got == PROJECT["scripts"]
    assert dist.version == PROJECT["version"]


def test_dependencies_are_pinned_and_the_peers_pin_the_same_versions():
    ours = pins()
    assert {"torch", "numpy", "onnx", "onnxruntime", "pytest"} <= set(ours)
    files = sorted(glob.glob(os.path.join(ROOT, "tests", "peers", "*", "requirements.txt"))
                   + glob.glob(os.path.join(ROOT, "tests", "fixtures", "*.requirements.txt"))
                   + [os.path.join(ROOT, "benches", "peers", "requirements.txt"),
                      os.path.join(ROOT, "models", "body", "requirements.txt")])
    assert len(files) > 5
    differ = []
    for path in files:
        for line in open(path):
            m = PIN.match(line.split("#")[0].strip())
            if m and m.group(1).lower() in ours and m.group(2) != ours[m.group(1).lower()]:
                differ.append(f"{os.path.relpath(path, ROOT)}: {m.group(0)}, pyproject.toml: {ours[m.group(1).lower()]}")
    assert not differ, differ
