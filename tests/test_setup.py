"""The set-up itself: what `make test` asks of the system in states where pieces are
missing (tests/system_deps.sh, run on a PATH of fakes), and a package build free of
warnings (setuptools' deprecations end in failed builds)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "system_deps.sh"


def _fake(bin_dir: Path, name: str, body: str = "exit 0") -> None:
    p = bin_dir / name
    p.write_text(f"#!/bin/sh\n{body}\n")
    p.chmod(0o755)


def _run(tmp_path: Path, tools: set[str], opencv_doc: bool, nodejs_version: str = ""):
    """Run the script with only `tools` on the PATH; returns (exit code, output, the
    apt-get calls it made)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for t in tools:
        _fake(bin_dir, t)
    log = tmp_path / "apt.log"
    _fake(bin_dir, "apt-get", f'echo "$@" >> "{log}"')
    _fake(bin_dir, "dpkg-query", f'[ -n "{nodejs_version}" ] && echo "{nodejs_version}"')
    data = tmp_path / "opencv-doc"
    data.mkdir()
    if opencv_doc:
        (data / "left01.jpg").write_bytes(b"")
    env = {
        "PATH": str(bin_dir),
        "OPENCV_DOC_DATA": str(data),
        "APT_GET": str(bin_dir / "apt-get"),
        "DPKG_QUERY": str(bin_dir / "dpkg-query"),
        "SUDO": "",
    }
    r = subprocess.run(
        ["/bin/sh", str(SCRIPT)], env=env, capture_output=True, text=True, timeout=30
    )
    calls = log.read_text().splitlines() if log.exists() else []
    return r.returncode, r.stdout + r.stderr, calls


def _installed(calls: list[str]) -> set[str]:
    assert len(calls) == 2 and calls[0].startswith("update"), calls
    words = calls[1].split()
    assert words[:3] == ["install", "-y", "-q"], calls
    return set(words[3:])


@pytest.mark.parametrize(
    ("tools", "opencv_doc", "nodejs_version", "expected"),
    [
        # the machine CI and the developers use: NodeSource's nodejs with npm bundled
        ({"node", "npm"}, False, "20.20.2-1nodesource1", {"chromium", "opencv-doc"}),
        ({"node", "npm", "chromium"}, False, "20.20.2-1nodesource1", {"opencv-doc"}),
        ({"node", "npm"}, True, "20.20.2-1nodesource1", {"chromium"}),
        # a bare Debian: everything, Debian's nodejs and npm together
        (set(), False, "", {"chromium", "opencv-doc", "nodejs", "npm"}),
        # Debian's own nodejs without its npm
        ({"node", "chromium"}, True, "18.19.0+dfsg-6~deb12u2", {"npm"}),
        # an npm on the PATH but no node: never npm again
        ({"npm", "chromium"}, True, "", {"nodejs"}),
    ],
)
def test_only_the_missing_pieces_are_installed(
    tmp_path, tools, opencv_doc, nodejs_version, expected
):
    code, out, calls = _run(tmp_path, tools, opencv_doc, nodejs_version)
    assert code == 0, out
    installed = _installed(calls)
    assert installed == expected, out
    assert "installing:" in out  # CI's log shows what it installed
    if "npm" in tools:
        assert "npm" not in installed


def test_nothing_missing_asks_apt_for_nothing(tmp_path):
    code, out, calls = _run(tmp_path, {"node", "npm", "chromium"}, True, "20.20.2-1nodesource1")
    assert code == 0 and calls == [], out
    assert "nothing to install" in out


@pytest.mark.parametrize("version", ["20.20.2-1nodesource1", ""])
def test_a_foreign_node_without_npm_is_a_clear_error_not_an_apt_conflict(tmp_path, version):
    code, out, calls = _run(tmp_path, {"node", "chromium"}, True, version)
    assert code == 1 and calls == [], out
    assert "has no npm beside it" in out


def test_make_test_runs_the_checked_set_up():
    r = subprocess.run(
        ["make", "-n", "-C", str(ROOT), "system-deps"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "sh tests/system_deps.sh" in r.stdout
    makefile = (ROOT / "Makefile").read_text()
    test_rule = next(line for line in makefile.splitlines() if line.startswith("test:"))
    assert "system-deps" in test_rule
    run_rule = next(line for line in makefile.splitlines() if line.startswith("run:"))
    assert "system-deps" not in run_rule  # `make run` needs nothing but Python


def test_the_package_builds_without_warnings(tmp_path):
    """A wheel and an editable wheel, through setuptools' PEP 517 hooks, print no warning
    (a deprecation printed today is a failed build later), and the licence is SPDX."""
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "node_modules")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("app", "drivers", "tracking"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    out = tmp_path / "dist"
    out.mkdir()
    code = (
        "import setuptools.build_meta as b\n"
        f"print('built', b.build_wheel({str(out)!r}))\n"
        f"print('built', b.build_editable({str(out)!r}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    r = subprocess.run(
        [sys.executable, "-W", "always", "-c", code],
        cwd=src,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    noisy = [ln for ln in log.splitlines() if "warn" in ln.lower() or "deprecat" in ln.lower()]
    assert not noisy, "\n".join(noisy)
    wheel = next(out.glob("omniteleop-*-py3-none-any.whl"))
    with zipfile.ZipFile(wheel) as z:
        meta = z.read(next(n for n in z.namelist() if n.endswith("METADATA"))).decode()
    assert "License-Expression: MIT" in meta
