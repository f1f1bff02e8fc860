"""The shared argument types: one comma-list parser for every command, its errors naming the bad value."""

from __future__ import annotations

import argparse

import pytest

from benchmarks import cli
from benchmarks.argtypes import UsageError, checked, comma_list, positive_float


def test_a_comma_list_keeps_its_items_in_order_without_blanks():
    assert comma_list(" rls, algebraic,,ekf ", "estimators", ("algebraic", "rls", "ekf")) == ("rls", "algebraic", "ekf")
    assert comma_list("rl:a.zip,oracle", "controllers") == ("rl:a.zip", "oracle")  # no choices: free-form


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("exp1,exp7,exp9", "--experiments: unknown 'exp7', 'exp9'; choose from exp1, exp2, exp3"),
        (" , ", "--experiments: no value in ' , '"),
        ("exp1,exp2,exp1", "--experiments: 'exp1' given twice in 'exp1,exp2,exp1'"),
    ],
)
def test_a_bad_comma_list_is_a_usage_error_naming_the_value(text, message):
    with pytest.raises(UsageError) as err:
        comma_list(text, "experiments", ("exp1", "exp2", "exp3"))
    assert str(err.value) == message


def test_items_outside_the_choices_are_read_by_the_item_type():
    assert comma_list("m1, 0.5,5", "payloads", ("m1", "m2"), item=positive_float) == ("m1", 0.5, 5.0)
    with pytest.raises(UsageError, match=r"^--payloads: expected a finite number > 0, got '-1'$"):
        comma_list("m1,-1", "payloads", ("m1", "m2"), item=positive_float)
    with pytest.raises(UsageError, match=r"^--payloads: '0.5', '0.50' given twice in '0.5,0.50'$"):
        comma_list("0.5,0.50", "payloads", ("m1",), item=positive_float)  # the same mass spelt two ways
    assert comma_list("3", "seeds", item=int) == (3,)
    with pytest.raises(UsageError, match=r"^--seeds: invalid literal"):
        comma_list("3,x", "seeds", item=int)


def test_checked_is_an_option_type_that_keeps_the_text():
    parser = argparse.ArgumentParser(prog="toy", exit_on_error=False)
    parser.add_argument("--payloads", type=checked(lambda t: comma_list(t, "payloads", ("m1",), item=positive_float)))
    assert parser.parse_args(["--payloads", "m1,2.5"]).payloads == "m1,2.5"
    with pytest.raises(argparse.ArgumentError, match=r"^argument --payloads: expected a finite number > 0, got 'nan'$"):
        parser.parse_args(["--payloads", "m1,nan"])


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["table2", "--estimators", "algebraic,kalman9"], "flexarm table2: error: --estimators: unknown 'kalman9'; "),
        (["table2", "--payloads", "m2,m2"], "flexarm table2: error: --payloads: 'm2' given twice in 'm2,m2'"),
        (["sweep", "--grid", "link.damping_error=0", "--experiments", "exp4"], "--experiments: unknown 'exp4'; "),
        (["sweep", "--grid", "link.damping_error=0", "--controllers", ","], "--controllers: no value in ','"),
        (["vibration", "--scenarios", "exp1,exp9"], "flexarm vibration: error: --scenarios: unknown 'exp9'; "),
        (["vibration", "--controllers", "oracle,oracle"], "--controllers: 'oracle' given twice in 'oracle,oracle'"),
        (["vibration", "--payloads", "m1,-2"], "error: argument --payloads: expected Table 1's m1, m2, m3 or a mass"),
    ],
)
def test_every_command_reads_its_comma_lists_the_same_way(argv, line, tmp_path, capsys):
    out = tmp_path / "out"
    try:
        status = cli.main([*argv, "--no-progress", "--out", str(out)])
    except SystemExit as stop:  # an option type's refusal is argparse's
        status = int(stop.code or 0)
    assert status == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert line in err, err
    assert not out.exists()
