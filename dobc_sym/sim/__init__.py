"""Closed-loop simulation: scenarios, continuous and sampled-time runs, Monte-Carlo batches.

- :mod:`.scenario`: the [simulation] table validated into a :class:`Scenario`;
- :mod:`.continuous`: the closed loop with and without the observer, integrated by CVODES;
- :mod:`.batch`: many plant-parameter samples at once (a robustness study);
- :mod:`.measure`: what a run is measured by (errors, divergence, the domain), for both;
- :mod:`.sampled`: the observer discretized and run at a sample time.
"""
from .batch import DEFAULT_MAX_RUNS, BatchResult, parameter_samples, simulate_batch
from .continuous import SimulationResult, simulate
from .measure import DivergenceWarning, DomainWarning, SimulationWarning
from .sampled import EulerStepWarning, simulate_sampled
from .scenario import DEFAULT_MAX_SAMPLES, Disturbance, Scenario, scenario_from_table

__all__ = ["DEFAULT_MAX_RUNS", "DEFAULT_MAX_SAMPLES", "BatchResult", "Disturbance",
           "DivergenceWarning", "DomainWarning", "EulerStepWarning", "Scenario",
           "SimulationResult", "SimulationWarning", "parameter_samples", "scenario_from_table",
           "simulate", "simulate_batch", "simulate_sampled"]
