"""Closed-loop simulation: scenarios, continuous and sampled-time runs, Monte-Carlo batches.

- :mod:`.scenario`: the [simulation] table validated into a :class:`Scenario`;
- :mod:`.continuous`: the closed loop with and without the observer, integrated by CVODES;
- :mod:`.batch`: many plant-parameter samples at once (a robustness study);
- :mod:`.sampled`: the observer discretized and run at a sample time.
"""
from .batch import BatchResult, parameter_samples, simulate_batch
from .continuous import SimulationResult, simulate
from .sampled import EulerStepWarning, simulate_sampled
from .scenario import Disturbance, Scenario, scenario_from_table

__all__ = ["BatchResult", "Disturbance", "EulerStepWarning", "Scenario", "SimulationResult",
           "parameter_samples", "scenario_from_table", "simulate", "simulate_batch",
           "simulate_sampled"]
