"""The README's test command on a machine where Qt cannot start (issue 17, item 8).

Each case runs pytest in a subprocess on a small project that uses this suite's
``conftest.py`` and two Qt tests (one ``napari``-marked, one using pytest-qt's ``qtbot``):

- Qt's platform plugin fails (a platform that does not exist: Qt aborts the process,
  as on a machine without X libraries): pytest exits 0, the Qt tests are skipped with
  one reason listing the Debian packages;
- the same with ``KATIMAGE_REQUIRE_GUI=1`` (CI): the Qt tests fail, pytest exits 1;
- the Qt binding cannot be imported at all (a missing shared library, simulated by a
  PyQt6 package that raises ImportError): pytest-qt is switched off, exit 0, skipped.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pytestqt", reason="pytest-qt is not installed (pip install katimage[test])")

HERE = Path(__file__).resolve().parent

TESTS = '''
import pytest

@pytest.mark.napari
def test_marked_viewer():
    from qtpy.QtWidgets import QApplication
    app = QApplication.instance() or QApplication([])
    assert app is not None

def test_uses_qtbot(qtbot):
    assert qtbot is not None

def test_plain():
    assert 1 + 1 == 2
'''


def _project(tmp_path: Path) -> Path:
    proj = tmp_path / "proj"
    proj.mkdir()
    shutil.copy(HERE / "conftest.py", proj / "conftest.py")
    (proj / "test_gui.py").write_text(TESTS, encoding="utf-8")
    (proj / "pytest.ini").write_text("[pytest]\naddopts = -ra -p no:cacheprovider\nmarkers =\n    napari: viewer\n",
                                     encoding="utf-8")
    return proj


def _pytest(proj: Path, drop=(), **env) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k not in ("KATIMAGE_REQUIRE_GUI", "PYTEST_ADDOPTS", *drop)}
    full.update(env)
    return subprocess.run([sys.executable, "-m", "pytest", str(proj), "-q"], cwd=proj, env=full,
                          capture_output=True, text=True, timeout=600)


def test_qt_abort_skips_with_one_reason_naming_the_debian_packages(tmp_path):
    proj = _project(tmp_path)
    res = _pytest(proj, QT_QPA_PLATFORM="katimage-no-such-platform")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "Fatal Python error" not in out
    assert "1 passed, 2 skipped" in out, out
    skipped = [ln for ln in out.splitlines() if ln.startswith("SKIPPED")]
    assert len(skipped) == 1 and skipped[0].startswith("SKIPPED [2]"), skipped
    for deb in ("xvfb", "xauth", "libxcb-icccm4", "libxcb-keysyms1", "libxcb-xinerama0", "libegl1", "libxcb-cursor0"):
        assert deb in skipped[0], deb


def test_no_display_and_no_xvfb_skips_cleanly(tmp_path):
    """A machine without Xvfb (pytest-xvfb finds none on PATH) and without a display."""
    proj = _project(tmp_path)
    res = _pytest(proj, drop=("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM", "XAUTHORITY"),
                  PATH=str(Path(sys.executable).parent))
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "Fatal Python error" not in out
    assert "1 passed, 2 skipped" in out, out
    assert "DISPLAY=unset" in out and "libxcb-cursor0" in out


def test_require_gui_turns_the_skip_into_a_failure(tmp_path):
    proj = _project(tmp_path)
    res = _pytest(proj, QT_QPA_PLATFORM="katimage-no-such-platform", KATIMAGE_REQUIRE_GUI="1")
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    assert "2 errors" in out and "1 passed" in out, out
    assert "KATIMAGE_REQUIRE_GUI=1 but napari/Qt tests skipped" in out


def test_unimportable_qt_binding_does_not_stop_pytest(tmp_path):
    proj = _project(tmp_path)
    fake = tmp_path / "fakeqt" / "PyQt6"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('raise ImportError("libEGL.so.1: cannot open shared object file")\n',
                                      encoding="utf-8")
    pythonpath = os.pathsep.join([str(fake.parent), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    res = _pytest(proj, PYTHONPATH=pythonpath, QT_API="pyqt6", PYTEST_QT_API="pyqt6")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "1 passed, 2 skipped" in out, out
    assert "libEGL.so.1" in out and "libxcb-icccm4" in out


def test_ci_script_requires_the_gui_and_runs_the_readme_command():
    ci = (HERE.parent / ".ci" / "run").read_text(encoding="utf-8")
    assert "export KATIMAGE_REQUIRE_GUI=1" in ci
    assert ci.rstrip().splitlines()[-1] == "pip install '.[test]' && pytest"
    from conftest import GUI_DEBS

    for deb in GUI_DEBS.split():
        assert deb in ci, deb
