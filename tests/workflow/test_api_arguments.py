"""Issue 28 item 4: the Python API speaks the command line's errors. Every public function
checks its arguments at entry and raises the documented InputError subclasses, which are
also what Python code catches: InputTypeError is a TypeError, MissingInputError a
FileNotFoundError, UnknownNameError a KeyError, and every InputError a ValueError."""

from __future__ import annotations

import numpy as np
import pytest

import dbbcal
from dbbcal.compensation.program_csv import read_program_csv
from dbbcal.errors import (
    InputError,
    InputTypeError,
    MissingInputError,
    UnknownNameError,
)
from dbbcal.metrology.circle_io import read_circle_csv
from dbbcal.metrology.interferometer import read_positioning_csv


@pytest.fixture(scope="module")
def model():
    return dbbcal.load_robot("epson-c4-a901")


def test_the_error_classes_are_what_python_code_catches():
    for cls, base in ((InputTypeError, TypeError), (MissingInputError, FileNotFoundError),
                      (UnknownNameError, KeyError), (InputError, ValueError)):
        assert issubclass(cls, InputError) and issubclass(cls, base)
        assert cls.exit_code == 2
    assert str(UnknownNameError("no such parameter 'x'")) == "no such parameter 'x'"
    assert str(MissingInputError("a.csv: no such file")) == "a.csv: no such file"


@pytest.mark.parametrize("bad", [None, 42, b"campaign.toml", 3.5, ["a.toml"]])
def test_read_campaign_refuses_what_is_not_a_path(bad):
    with pytest.raises(InputTypeError, match="read_campaign: path"):
        dbbcal.read_campaign(bad)
    with pytest.raises(TypeError):
        dbbcal.read_campaign(bad)


def test_read_campaign_refuses_a_config_that_is_not_one(tmp_path):
    with pytest.raises(InputTypeError, match=r"config: expected a dbbcal\.CalibrationConfig, "
                       "got str"):
        dbbcal.read_campaign(tmp_path / "campaign.toml", config="lm")
    with pytest.raises(InputTypeError, match="allow_outside_data"):
        dbbcal.read_campaign(tmp_path / "campaign.toml", allow_outside_data="no")


def test_a_missing_campaign_is_a_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such campaign file"):
        dbbcal.read_campaign(tmp_path / "none.toml")
    with pytest.raises(MissingInputError):
        read_circle_csv(tmp_path / "none.csv")


@pytest.mark.parametrize("bad", [None, 42, b"x.csv", {"a": 1}])
def test_verify_refuses_what_is_not_paths(bad):
    with pytest.raises(InputTypeError, match="verify: after"):
        dbbcal.verify(bad)


def test_verify_checks_its_numbers(tmp_path):
    with pytest.raises(InputError, match="verify: length_mm"):
        dbbcal.verify(tmp_path / "a.csv", length_mm=float("nan"))
    with pytest.raises(InputTypeError, match="verify: range_mm"):
        dbbcal.verify(tmp_path / "a.csv", range_mm="1")
    with pytest.raises(InputError, match="no files"):
        dbbcal.verify([])


def test_compensate_refuses_nan_and_strings(model):
    with pytest.raises(InputError, match="NaN") as nan:
        dbbcal.compensate(model, q_rad=np.full((2, 6), np.nan), nominal=model)
    assert isinstance(nan.value, ValueError)
    with pytest.raises(InputTypeError, match="compensate: program"):
        dbbcal.compensate(model, q_rad=["a", "b"], nominal=model)
    with pytest.raises(InputError, match="6 \\(one per joint\\)"):
        dbbcal.compensate(model, q_rad=np.zeros((2, 5)), nominal=model)
    with pytest.raises(InputTypeError, match="expected a Calibration or a RobotModel"):
        dbbcal.compensate("cal/calibrated_robot.toml", q_rad=np.zeros((1, 6)), nominal=model)
    with pytest.raises(InputError, match="tol_mm"):
        dbbcal.compensate(model, q_rad=np.zeros((1, 6)), nominal=model, tol_mm=-1)
    with pytest.raises(InputTypeError, match="position_only"):
        dbbcal.compensate(model, q_rad=np.zeros((1, 6)), nominal=model, position_only="yes")


def test_readers_refuse_what_is_not_a_path(tmp_path):
    with pytest.raises(InputTypeError, match="joint program"):
        read_program_csv(None)
    with pytest.raises(InputTypeError, match="interferometer CSV"):
        read_positioning_csv(5)
    with pytest.raises(InputTypeError, match="read_circle_csv: path"):
        read_circle_csv(b"p.csv")
    with pytest.raises(InputError, match="NUL"):
        read_circle_csv("p\0.csv")
    with pytest.raises(InputTypeError, match="n_joints"):
        read_program_csv(tmp_path / "p.csv", n_joints="6")
    with pytest.raises(InputTypeError, match="range_mm"):
        read_circle_csv(tmp_path / "p.csv", range_mm="1")
    with pytest.raises(InputTypeError, match="load_robot"):
        dbbcal.load_robot(None)


def test_robot_model_methods(model):
    with pytest.raises(InputTypeError):
        model.fk("0,0,0,0,0,0")
    with pytest.raises(InputError, match="shape"):
        model.fk(np.zeros(5))
    with pytest.raises(UnknownNameError, match="unknown parameter 'd9'") as err:
        model.perturbed({"d9": 1.0})
    assert isinstance(err.value, KeyError)
    with pytest.raises(InputTypeError, match="mapping"):
        model.perturbed(["d1"])
    with pytest.raises(InputTypeError):
        model.with_params(["a"] * model.params.size)
    with pytest.raises(InputTypeError):
        model.ik({"x": 1}, np.zeros(6))


def test_analyse_and_calibrate_refuse_other_objects():
    for fn in (dbbcal.analyse, dbbcal.calibrate):
        with pytest.raises(InputTypeError, match="campaign: expected a Campaign"):
            fn(42)
        with pytest.raises(InputTypeError, match="config"):
            fn("c.toml", config={"method": "lm"})
    with pytest.raises(InputTypeError, match="progress"):
        dbbcal.calibrate("c.toml", progress="bar")
