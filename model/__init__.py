"""quadgen.model: parameter files and the symbolic (SymPy) quadrotor model.

Conventions are those of MODEL.md; equation numbers are those of Idrissi & Annaz.
"""

from quadgen.model.errors import ParameterError, QuadgenError, QuadgenWarning
from quadgen.model.parameters import Parameters, load_parameters
from quadgen.model.quadrotor import QuadrotorModel, build_model

__all__ = [
    "ParameterError",
    "Parameters",
    "QuadgenError",
    "QuadgenWarning",
    "QuadrotorModel",
    "build_model",
    "load_parameters",
]
