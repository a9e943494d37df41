"""The core and the CLI never import Qt, napari or magicgui (napari is an optional extra).

Each check runs in a fresh interpreter (a subprocess), because this test session itself
may have imported napari for the plugin tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

GUI_PACKAGES = ("PyQt6", "PyQt5", "PySide6", "PySide2", "qtpy", "napari", "magicgui", "vispy", "superqt")

# A meta-path hook records who imports a GUI package (the traceback names the culprit),
# then the script does the work and prints the GUI modules found in sys.modules.
_PRELUDE = textwrap.dedent(
    f"""
    import importlib.abc, json, sys, traceback
    GUI = {GUI_PACKAGES!r}
    culprits = []
    class _Spy(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in GUI and not culprits:
                culprits.append("".join(traceback.format_stack(limit=12)))
            return None
    sys.meta_path.insert(0, _Spy())
    """
)
_EPILOGUE = textwrap.dedent(
    """
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in GUI)
    print("@@" + json.dumps({"loaded": loaded, "culprit": culprits[0] if culprits else ""}))
    """
)


def _gui_modules_after(body: str, tmp_path) -> dict:
    script = _PRELUDE + textwrap.dedent(body) + _EPILOGUE
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("@@")][-1]
    return json.loads(line[2:])


def test_gui_packages_are_installed_so_the_check_means_something():
    import importlib.util

    if importlib.util.find_spec("napari") is None:  # pragma: no cover - CI installs [test]
        pytest.fail("napari is not installed: install katimage[test] (the check below would be vacuous)")


def test_import_katimage_and_all_plugins_without_qt(tmp_path):
    result = _gui_modules_after(
        """
        import katimage
        import katimage.registry as reg
        for kind in reg.KINDS:
            reg.available(kind)          # imports every built-in plugin module
        """,
        tmp_path,
    )
    assert result["loaded"] == [], result["culprit"]


def test_cli_help_and_subcommands_without_qt(tmp_path):
    result = _gui_modules_after(
        """
        import contextlib, io
        from katimage.cli.main import main
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            try:
                main(["--help"])               # imports every subcommand module
            except SystemExit as exc:
                assert exc.code == 0, exc.code
            assert main(["gamma", "--particle", "316L", "--substrate", "UPVC",
                         "--velocity", "1.4", "--dc-um", "46", "--json"]) == 0
            assert main(["plugins", "-v"]) == 0
            import numpy as np
            from katimage.imageio import write_tiff
            img = np.full((64, 64), 200, np.uint8)
            img[20:40, 20:40] = 40
            write_tiff("f.tif", img, 1.0)
            assert main(["measure", "f.tif", "--csv", "p.csv"]) == 0
        assert "usage" in out.getvalue()
        """,
        tmp_path,
    )
    assert result["loaded"] == [], result["culprit"]


def test_console_script_help_runs(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "katimage.cli.main", "--help"], capture_output=True, text=True, timeout=120,
        cwd=tmp_path,  # the installed package, not the source folder
    )
    assert proc.returncode == 0, proc.stderr
    assert "katimage" in proc.stdout
