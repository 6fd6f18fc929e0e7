"""``raytrack simulate --seconds``: a duration that is no number of epochs is one line naming --seconds."""

from __future__ import annotations

import pytest

from raytrack.cli import main
from raytrack.errors import InputError
from raytrack.simulation.scenario import ScenarioConfig


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "Infinity", "0", "-3", "1e999", "ten"])
def test_the_cli_refuses_a_duration_that_is_not_finite_and_positive(value, capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "shoebox", "--seconds", value, "--quiet", "--no-rrd"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --seconds:" in err and "Traceback" not in err
    assert len(err.strip().splitlines()[-1]) < 200


@pytest.mark.parametrize("seconds", [float("inf"), float("nan"), 1e308, 2e7, 0.0, -1.0])
def test_the_config_refuses_seconds_that_give_no_epoch_count(seconds):
    with pytest.raises(InputError, match=r"seconds must be finite, > 0 and give at most 1e8 epochs, got"):
        ScenarioConfig(seconds=seconds, rate_hz=10.0)
    assert ScenarioConfig(seconds=40.0).seconds == 40.0


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-1", "fast"])
def test_the_cli_refuses_a_rate_that_is_not_finite_and_positive(value, capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "shoebox", "--rate-hz", value, "--quiet", "--no-rrd"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --rate-hz:" in err and "Traceback" not in err


@pytest.mark.parametrize("rate", [float("inf"), float("nan"), 0.0, -2.0])
def test_the_configs_refuse_rates_and_durations_that_are_not_finite(rate):
    from raytrack.learning.scorecard import ScorecardConfig

    with pytest.raises(InputError, match="rate_hz must be a finite number > 0"):
        ScenarioConfig(rate_hz=rate)
    with pytest.raises(InputError, match="seconds must be finite and > 0"):
        ScorecardConfig(seconds=rate if rate != 0.0 else float("inf"))
