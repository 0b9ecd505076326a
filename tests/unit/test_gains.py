"""The default gains are what the documented procedure gives."""

from __future__ import annotations

import pytest

from controller.laws import LawParams
from uwarm_hil.experiments import experiment
from uwarm_hil.experiments.gains import gains_from_bound


def test_defaults_come_from_the_uncertainty_bound_procedure() -> None:
    bound = experiment.design_bound()
    procedure = gains_from_bound(LawParams(), "sm_pidfc_exp", bound, experiment.GAIN_MARGIN)
    defaults = LawParams()
    for name in ("smc_gain", "n1", "n2"):
        for ours, theirs in zip(getattr(defaults, name), getattr(procedure, name), strict=True):
            assert ours == pytest.approx(theirs, rel=0.03), (name, ours, theirs)
    assert defaults.smc_gain == defaults.n1  # equal switching authority for all laws
