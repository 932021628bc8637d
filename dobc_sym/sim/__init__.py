"""Closed-loop simulation: scenarios, continuous and sampled-time runs, Monte-Carlo batches.

- :mod:`.scenario`: the [simulation] table validated into a :class:`Scenario`;
- :mod:`.continuous`: the closed loop with and without the observer, integrated by CVODES;
- :mod:`.batch`: many plant-parameter samples at once (a robustness study);
- :mod:`.measure`: what a run is measured by (errors, divergence, the domain), for both;
- :mod:`.result`: a run's arrays, its summary and CSV, one path for every shape;
- :mod:`.sampled`: the observer discretized and run at a sample time.
"""
import importlib

#: public name -> its module; imported on first use, so that reading a [simulation] table
#: (scenario, cheap) does not load numpy and CasADi (the simulators)
_WHERE = {
    "DEFAULT_MAX_RUNS": "batch", "BatchResult": "batch", "check_runs": "batch",
    "check_seed": "batch",
    "parameter_samples": "batch", "design_parameter_samples": "batch",
    "simulate_batch": "batch", "SimulationResult": "result", "simulate": "continuous",
    "DivergenceWarning": "measure", "DomainWarning": "measure", "SimulationWarning": "measure",
    "SettleTimeWarning": "measure",
    "EulerStepWarning": "sampled", "simulate_sampled": "sampled",
    "DEFAULT_MAX_SAMPLES": "scenario", "Disturbance": "scenario", "Scenario": "scenario",
    "DefaultScenarioWarning": "scenario",
    "scenario_from_table": "scenario",
}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
