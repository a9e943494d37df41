"""Test-session setup: the napari/Qt tests run only where a Qt viewer can start.

The README's test command (``pip install '.[test]' && pytest``) must work on any machine.
Qt aborts the whole process (``Fatal Python error: Aborted``) when its platform plugin
cannot load (no display, missing X or OpenGL libraries), so whether a viewer can start
is probed once, in a subprocess, before the first test that needs Qt. When it cannot,
those tests skip with one reason naming the Debian packages to install; with
``KATIMAGE_REQUIRE_GUI=1`` (set by ``.ci/run``) they fail instead, so CI runs them for real.

A Qt binding that cannot even be imported (a missing ``libEGL.so.1`` ...) would make
pytest-qt's own ``pytest_configure`` raise and end the session before any test; that is
checked first, in this process (an import error cannot abort), and pytest-qt is then
switched off for the session.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

# the disk cache of derived tables (katimage._cache): one per test session, not the user's,
# shared with the CLI subprocesses the tests start
if "KATIMAGE_CACHE_DIR" not in os.environ:
    os.environ["KATIMAGE_CACHE_DIR"] = tempfile.mkdtemp(prefix="katimage-test-cache-")
    atexit.register(shutil.rmtree, os.environ["KATIMAGE_CACHE_DIR"], True)

#: Debian/Ubuntu packages the viewer tests need (the same list as .ci/run)
GUI_DEBS = ("xvfb xauth libgl1 libegl1 libxkbcommon-x11-0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 "
            "libxcb-randr0 libxcb-render-util0 libxcb-xinerama0 libxcb-xfixes0 libxcb-shape0 libxcb-cursor0 "
            "libdbus-1-3 libfontconfig1")
#: fixtures that create a QApplication (pytest-qt, napari)
QT_FIXTURES = frozenset({"qtbot", "qapp", "qapp_args", "qtmodeltester", "make_napari_viewer", "make_napari_viewer_proxy"})
REQUIRE_ENV = "KATIMAGE_REQUIRE_GUI"

#: the probe: what the viewer tests do first (a QApplication, a napari viewer)
_PROBE = """
import sys
from qtpy.QtWidgets import QApplication
app = QApplication.instance() or QApplication(sys.argv[:1])
import napari
viewer = napari.Viewer(show=False)
viewer.close()
print("katimage-gui-probe-ok")
"""

_state: dict[str, str | None] = {}


def gui_required() -> bool:
    """True when ``KATIMAGE_REQUIRE_GUI`` is set to a true value (CI)."""
    return os.environ.get(REQUIRE_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _reason(detail: str) -> str:
    return (f"napari/Qt tests skipped: a Qt viewer cannot start here ({detail}). On Debian/Ubuntu install: "
            f"apt-get install {GUI_DEBS} (pytest-xvfb then starts Xvfb itself); "
            f"{REQUIRE_ENV}=1 turns this skip into a failure")


def _last_line(text: str) -> str:
    """The most telling line of an error output (Qt's 'could not ...', else the last one)."""
    lines = [ln.strip() for ln in (text or "").splitlines() if ln.strip()]
    telling = [ln for ln in lines if any(w in ln.lower() for w in ("could not", "cannot", "error"))]
    return (telling or lines or ["no output"])[-1][:300]


def probe_gui(timeout_s: float = 180.0) -> str | None:
    """Start a QApplication and a napari viewer in a subprocess; None when it works, else why not."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=timeout_s,
                              env=os.environ.copy())
    except subprocess.TimeoutExpired:
        return f"the probe did not finish in {timeout_s:.0f} s"
    except OSError as exc:
        return f"the probe could not run: {exc}"
    if proc.returncode == 0 and "katimage-gui-probe-ok" in proc.stdout:
        return None
    how = f"killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exit code {proc.returncode}"
    return f"probe {how}: {_last_line(proc.stderr)}; DISPLAY={os.environ.get('DISPLAY', 'unset')}"


def _needs_qt(item: pytest.Item) -> bool:
    return item.get_closest_marker("napari") is not None or bool(QT_FIXTURES & set(getattr(item, "fixturenames", ())))


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Before pytest-qt's own configure: can it import a Qt binding? If not, switch it off."""
    plugin = config.pluginmanager.get_plugin("pytest-qt")
    if plugin is None:
        return
    try:
        from pytestqt.qt_compat import qt_api

        qt_api.set_qt_api(config.getini("qt_api"))
    except Exception as exc:  # ImportError of a missing shared library, pytest.UsageError ...
        _state["import_error"] = f"the Qt binding cannot be imported: {type(exc).__name__}: {_last_line(str(exc))}"
        # the historic pytest_configure call already holds pytest-qt's implementation: neutralize it
        for impl in config.hook.pytest_configure.get_hookimpls():
            if impl.plugin is plugin:
                impl.function = lambda *args, **kwargs: None
        config.pluginmanager.unregister(plugin)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Probe once (after pytest-xvfb has started Xvfb) when a collected test needs Qt."""
    if not any(_needs_qt(it) for it in items):
        return
    detail = _state.get("import_error") or probe_gui()
    _state["skip_reason"] = None if detail is None else _reason(detail)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    reason = _state.get("skip_reason")
    if reason and _needs_qt(item):
        if gui_required():
            pytest.fail(f"{REQUIRE_ENV}=1 but {reason}", pytrace=False)
        pytest.skip(reason)


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    reason = _state.get("skip_reason")
    if reason:
        terminalreporter.write_line(("FAILED (" + REQUIRE_ENV + "=1): " if gui_required() else "") + reason,
                                    yellow=not gui_required(), red=gui_required())
