"""The one parser of quantities with units that every command uses."""

import pytest

from engine.units import QuantityError, parse_quantities, parse_quantity
from tests.helpers import run_cli


@pytest.mark.parametrize(
    "text,kind,value",
    [
        ("50kg", "mass", 50.0),
        ("50 kg", "mass", 50.0),
        ("500g", "mass", 0.5),
        ("-500N", "force", -500.0),
        ("1.5kN", "force", 1500.0),
        ("10s", "time", 10.0),
        ("500ms", "time", 0.5),
        ("2min", "time", 120.0),
        ("133m", "length", 133.0),
        ("20", "time", 20.0),
        (7, "time", 7.0),
        ("1e2 ms", "time", 0.1),
    ],
)
def test_quantities_in_their_base_units(text, kind, value):
    assert parse_quantity(text, kind, "--x") == pytest.approx(value)


@pytest.mark.parametrize("text", ["50lb", "kg", "", "fifty", "5 0kg", "nan", "inf kg", True, "10 s s"])
def test_refusals_are_one_line_with_the_same_wording(text):
    with pytest.raises(QuantityError) as info:
        parse_quantity(text, "mass", "--pendulum")
    message = str(info.value)
    assert message.startswith("--pendulum must be a") and "\n" not in message and "50kg" in message


def test_limits_and_lists():
    with pytest.raises(QuantityError, match="positive"):
        parse_quantity("0s", "time", "--seconds", positive=True)
    with pytest.raises(QuantityError, match=">= 0"):
        parse_quantity("-1s", "time", "--push-at", nonnegative=True)
    assert parse_quantities("500ms, 2s", "time", "--at") == [0.5, 2.0]
    with pytest.raises(QuantityError, match="increasing"):
        parse_quantities("2s,1s", "time", "--at")


@pytest.mark.slow
def test_every_command_uses_it(tmp_path):
    for args in (
        ["perturb", str(tmp_path), "--force", "3lb"],
        ["analyze", str(tmp_path), "--seconds", "tens"],
        ["switch", str(tmp_path), str(tmp_path), "--at", "1h"],
        ["perturb", str(tmp_path), "--pendulum", "5t"],
    ):
        result = run_cli(*args)
        assert result.returncode == 2 and " must be a" in result.stderr and "Traceback" not in result.stderr, args
