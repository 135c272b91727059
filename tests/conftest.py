"""Fixtures shared by the test modules: the plant and estimator FMUs of the small FMU
scenario, built once per run."""

from __future__ import annotations

import pytest
from _fmus import SCENARIO

from mgrs_fmu.fmi.export.builder import build_estimator_fmu, build_plant_fmu
from models.scenario_toml import load_scenario


@pytest.fixture(scope="session")
def plant_fmu(tmp_path_factory):
    """The plant FMU (FMI 2.0) of ``SCENARIO``, and that scenario."""
    d = tmp_path_factory.mktemp("fmu")
    (d / "sc.toml").write_text(SCENARIO)
    return build_plant_fmu(d / "out", d / "sc.toml"), load_scenario(d / "sc.toml")


@pytest.fixture(scope="session")
def estimator_fmu(tmp_path_factory):
    """The estimator FMU (FMI 2.0) of ``SCENARIO``."""
    d = tmp_path_factory.mktemp("efmu")
    (d / "sc.toml").write_text(SCENARIO)
    return build_estimator_fmu(d / "out", d / "sc.toml")
