"""`katimage gamma`: numbers, JSON, and one-line errors with exit code 2."""

import json
import subprocess
import sys

import pytest

from katimage.cli.main import main


def run_cli(*args, capsys):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_table2_first_column_json(capsys):
    code, out, _ = run_cli(
        "gamma", "--velocity", "1.8", "--dc-um", "66.4", "--particle", "borosilicate", "--substrate", "borosilicate",
        "--json", capsys=capsys,
    )
    assert code == 0
    d = json.loads(out)
    for key in ("gamma_J_m2", "gamma_td_J_m2", "t_c_s", "K_Pa", "d_c_um", "v_m_s"):
        assert key in d
    assert d["gamma_J_m2"] == pytest.approx(44.8, abs=0.05)
    assert d["gamma_td_J_m2"] == pytest.approx(44.0, abs=0.05)
    assert d["t_c_s"] == pytest.approx(201.3e-9, abs=0.05e-9)


def test_text_output_names_equations(capsys):
    code, out, _ = run_cli("gamma", "--velocity", "1.40", "--dc-um", "46", "--particle", "316L", "--substrate", "UPVC", capsys=capsys)
    assert code == 0
    assert "Eq. 12" in out and "17.18" in out and "4.334e+09" in out


def test_drop_height_and_eq14(capsys):
    code, out, _ = run_cli(
        "gamma", "--drop-height-m", "0.1", "--dc-um", "46", "--a0-um", "3.5", "--diameter-um", "46",
        "--sigma-a0-um", "0.1", "--particle", "316L", "--substrate", "UPVC", "--json", capsys=capsys,
    )
    assert code == 0
    d = json.loads(out)
    assert d["v_m_s"] == pytest.approx((2 * 9.80665 * 0.1) ** 0.5)
    K = d["K_Pa"]
    assert d["gamma_a0_J_m2"] == pytest.approx((3.5e-6) ** 3 * K / (6 * 3.141592653589793 * (23e-6) ** 2))
    assert d["gamma_a0_err_J_m2"] == pytest.approx(d["gamma_a0_J_m2"] * 3 * 0.1 / 3.5)


def test_custom_materials(capsys):
    code, out, _ = run_cli(
        "gamma", "--velocity", "1.4", "--dc-um", "46", "--particle-rho", "7980", "--particle-E", "2.11e11",
        "--particle-nu", "0.3", "--substrate", "UPVC", "--json", capsys=capsys,
    )
    assert code == 0 and json.loads(out)["gamma_J_m2"] == pytest.approx(17.175, abs=1e-3)


BAD = [
    (["--velocity", "1.4", "--dc-um", "46", "--particle", "unobtainium", "--substrate", "UPVC"], "unobtainium"),
    (["--dc-um", "46", "--particle", "316L", "--substrate", "UPVC"], "--velocity"),
    (["--velocity", "1.4", "--particle", "316L", "--substrate", "UPVC"], "nothing to compute"),
    (["--velocity", "1.4", "--dc-um", "46", "--substrate", "UPVC"], "--particle"),
    (["--velocity", "-1", "--dc-um", "46", "--particle", "316L", "--substrate", "UPVC"], "'-1'"),
    (["--velocity", "0", "--dc-um", "46", "--particle", "316L", "--substrate", "UPVC"], "'0'"),
    (["--velocity", "nan", "--dc-um", "46", "--particle", "316L", "--substrate", "UPVC"], "'nan'"),
    (["--velocity", "1.4", "--dc-um", "inf", "--particle", "316L", "--substrate", "UPVC"], "'inf'"),
    (["--velocity", "1.4", "--dc-um", "46", "--particle-rho", "1000", "--particle-E", "1e9", "--particle-nu", "0.5",
      "--substrate", "UPVC"], "nu = 0.5"),
    (["--velocity", "1.4", "--dc-um", "46", "--particle-rho", "1000", "--particle-E", "1e9", "--particle-nu", "-1.2",
      "--substrate", "UPVC"], "nu = -1.2"),
    (["--velocity", "1.4", "--dc-um", "46", "--particle-rho", "1000", "--substrate", "UPVC"], "missing E_Pa, nu"),
    (["--a0-um", "3", "--particle", "316L", "--substrate", "UPVC"], "--diameter-um"),
    (["--velocity", "1.4", "--dc-um", "46", "--sigma-dc-um", "nan", "--particle", "316L", "--substrate", "UPVC"], "sigma-dc-um"),
]


@pytest.mark.parametrize("args, needle", BAD)
def test_bad_input_exit_2_one_line(args, needle, tmp_path):
    """Subprocess: exit code 2, a one-line message naming the value, no traceback.

    Run outside the checkout (cwd=tmp_path) so that the installed package is imported,
    not the source folder: ``plugins/`` becomes ``katimage.plugins`` only when installed.
    """
    p = subprocess.run([sys.executable, "-m", "katimage.cli.main", "gamma", *args], capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert needle in lines[0]


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "gamma" in capsys.readouterr().out


def test_mistyped_command_is_named(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["mesure", "x.tif"]) == 2
    assert "did you mean 'katimage measure'" in capsys.readouterr().err
