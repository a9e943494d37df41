"""The command line on hard input: exit 0 with finite numbers, or exit 2 with one line.

Never a traceback, never NaN/inf printed, never a JSON document that is not JSON.
"""

import json
import math

import pytest

from katimage.cli.main import _available_modules, main

MATS = ["--particle", "316L", "--substrate", "UPVC"]


def _run(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_clean_error(rc, out, err):
    assert rc == 2, (rc, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "nan" not in out.lower() and "inf" not in out.lower()


@pytest.mark.parametrize(
    "args",
    [
        ["--velocity", "1e-3", "--dc-um", "1e-2"],
        ["--velocity", "1e3", "--dc-um", "2e4"],
        ["--drop-height-m", "1e-6", "--dc-um", "50"],
        ["--a0-um", "1e-3", "--diameter-um", "0.02"],
        ["--a0-um", "1e3", "--diameter-um", "2e4", "--sigma-a0-um", "1", "--sigma-diameter-um", "1"],
        ["--velocity", "1.4", "--dc-um", "46", "--particle-rho", "100", "--particle-E", "1e6", "--particle-nu", "0.49"],
    ],
)
def test_extreme_but_valid_inputs_give_finite_json(capsys, args):
    argv = ["gamma", *args, "--json"]
    if "--particle-rho" not in args:
        argv += MATS
    else:
        argv += ["--substrate", "316L"]
    rc, out, err = _run(capsys, argv)
    assert rc == 0, err
    data = json.loads(out)
    for key, value in data.items():
        if isinstance(value, float):
            assert math.isfinite(value) and value >= 0, (key, value)
    gammas = [data[k] for k in ("gamma_J_m2", "gamma_a0_J_m2") if k in data]
    assert gammas and all(g > 0 for g in gammas)


@pytest.mark.parametrize(
    "args",
    [
        ["--velocity", "nan", "--dc-um", "46"],
        ["--velocity", "inf", "--dc-um", "46"],
        ["--velocity", "0", "--dc-um", "46"],
        ["--velocity", "-1", "--dc-um", "46"],
        ["--velocity", "1.4", "--dc-um", "1e999"],
        ["--velocity", "1.4", "--dc-um", "abc"],
        ["--velocity", "1.4", "--dc-um", "46", "--sigma-velocity", "-1"],
        ["--velocity", "1.4", "--dc-um", "46", "--sigma-dc-um", "nan"],
        ["--velocity", "1.4", "--dc-um", "46", "--particle-nu", "0.5"],
        ["--velocity", "1.4", "--drop-height-m", "1", "--dc-um", "46"],
        ["--dc-um", "46"],
        ["--a0-um", "2"],
        [],
    ],
)
def test_invalid_inputs_exit_2_with_one_line(capsys, args):
    _assert_clean_error(*_run(capsys, ["gamma", *args, *MATS]))



@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_overflowing_result_is_an_error_not_inf(capsys, json_flag):
    rc, out, err = _run(capsys, ["gamma", "--velocity", "1e300", "--dc-um", "50", *MATS, *json_flag])
    _assert_clean_error(rc, out, err)



def test_underflowing_result_is_an_error_not_zero(capsys):
    rc, out, err = _run(capsys, ["gamma", "--velocity", "1e-300", "--dc-um", "1e-300", *MATS, "--json"])
    _assert_clean_error(rc, out, err)


def test_no_command_and_unknown_options(capsys):
    rc, out, _ = _run(capsys, [])
    assert rc == 2 and "usage" in out.lower()
    for argv in (["gamma", "--no-such-flag"], ["--no-such-flag"]):
        rc, out, err = _run(capsys, argv)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("name", sorted(_available_modules()))
def test_every_subcommand_has_help(capsys, name):
    rc, out, err = _run(capsys, [name, "--help"])
    assert rc == 0 and name in out and not err
