"""The tables and keys of a model file, in the order files are written (read by model/toml.py,
written by model/write.py)."""

#: the keys of [observer], in the order files write them
OBSERVER_KEYS = ("p0", "bandwidth", "nominal", "disturbance_rate", "error_bound")
TOP_KEYS = ("name", "states", "input", "disturbance", "inputs", "disturbances", "parameters", "definitions", "dynamics",
            "observer",
             "domain", "controller", "simulation")
