"""The plant: the safe expression parser, the validated system, and model files."""
from .system import ControlAffineSystem
from .toml import load_model, model_from_dict

__all__ = ["ControlAffineSystem", "load_model", "model_from_dict"]
